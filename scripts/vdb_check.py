#!/usr/bin/env python3
"""Independent check of l0flow's OpenVDB output with OpenVDB's own reader (pyopenvdb).

Reads the .vdb frames l0flow wrote and compares them with what it meant to write: the
same in-between written as .uni (mantaflow's format, read here with a few lines of numpy).

  Blender layout: grid phi, class level set, background 0, a pure scale transform (voxel =
    file_voxel_size, index (0,0,0) at world 0), every voxel active, file_base_resolution =
    the grid, values = the .uni's in cells (bit-exact for float, the nearest half for half);
  sparse layout: class level set, background = 3 voxels in world units, the voxel size and
    placement given, active voxels = those with |phi| < 3 cells, their values = phi x voxel,
    every inactive voxel at +-background with phi's sign.

Usage (Debian: apt-get install python3-openvdb):
  l0flow interpolate A B --flow-ab a2b.npz --flow-ba b2a.npz --alpha 0.5 -o uni/
  l0flow interpolate ... -o dense/ --format vdb
  l0flow interpolate ... -o sparse/ --format vdb --vdb-layout sparse
  /usr/bin/python3 scripts/vdb_check.py uni/alpha_0.50/data dense/alpha_0.50/data [--half]
  /usr/bin/python3 scripts/vdb_check.py uni/alpha_0.50/data sparse/alpha_0.50 --sparse \
      [--voxel 0.0625] [--origin=X,Y,Z] [--half]
(--voxel/--origin: the sparse grid's voxel size and domain low corner; default Blender's
2 m domain centred at the origin.) Exit status 0 when every frame matches.
"""
import argparse
import gzip
import os
import sys

import numpy as np
import pyopenvdb as vdb


def read_uni(path):
    """A mantaflow .uni grid as an (x, y, z) float32 array."""
    with gzip.open(path, "rb") as f:
        b = f.read()
    nx, ny, nz = np.frombuffer(b, "<i4", 3, 4)
    data = np.frombuffer(b, "<f4", nx * ny * nz, 292)
    return data.reshape(nz, ny, nx).transpose(2, 1, 0)


def check_dense(g, phi, half, voxel):
    n = phi.shape
    meta = dict(g.metadata)
    bad = []
    want = phi.astype(np.float16).astype(np.float32) if half else phi

    def expect(what, got, exp):
        if got != exp:
            bad.append("%s: %r, expected %r" % (what, got, exp))

    expect("name", g.name, "phi")
    expect("class", g.gridClass, vdb.GridClass.LEVEL_SET)
    expect("background", g.background, 0.0)
    expect("half", g.saveFloatAsHalf, half)
    expect("voxel size", g.transform.voxelSize(), (voxel,) * 3)
    expect("index (0,0,0) in world", g.transform.indexToWorld((0, 0, 0)), (0.0, 0.0, 0.0))
    expect("active voxels", g.activeVoxelCount(), int(np.prod(n)))
    expect("active box", g.evalActiveVoxelBoundingBox(),
           ((0, 0, 0), tuple(int(k) - 1 for k in n)))
    expect("file_base_resolution", meta.get("file_base_resolution"), tuple(int(k) for k in n))
    expect("file_voxel_size", meta.get("file_voxel_size"), float(np.float32(voxel)))
    a = np.zeros(n, np.float32)
    g.copyToArray(a, ijk=(0, 0, 0))
    diff = np.abs(a - want).max()
    if not np.array_equal(a.view(np.uint32), want.view(np.uint32)):
        bad.append("values differ (max |diff| %g)" % diff)
    return bad, diff


def check_sparse(g, phi, half, voxel, low):
    n = phi.shape
    bad = []
    band = 3.0
    bg = np.float32(band * voxel)
    if half:
        bg = np.float32(np.float16(bg))

    def expect(what, got, exp, tol=0.0):
        if (abs(got - exp) > tol) if isinstance(exp, float) else got != exp:
            bad.append("%s: %r, expected %r" % (what, got, exp))

    expect("class", g.gridClass, vdb.GridClass.LEVEL_SET)
    expect("background", float(g.background), float(bg), 1e-7)
    expect("half", g.saveFloatAsHalf, half)
    expect("voxel size", g.transform.voxelSize(), (voxel,) * 3)
    centre0 = tuple(low[k] + 0.5 * voxel for k in range(3))
    w = g.transform.indexToWorld((0, 0, 0))
    expect("index (0,0,0) in world", tuple(round(x, 9) for x in w),
           tuple(round(x, 9) for x in centre0))
    active = np.abs(phi) < band
    expect("active voxels", g.activeVoxelCount(), int(active.sum()))
    # Values: copy a box one block larger than the domain (the outside is the background).
    m = 8
    a = np.zeros(tuple(k + 2 * m for k in n), np.float32)
    g.copyToArray(a, ijk=(-m, -m, -m))
    inner = a[m:-m, m:-m, m:-m]
    want = (phi * np.float32(voxel)).astype(np.float32)
    if half:
        want = want.astype(np.float16).astype(np.float32)
    if not np.allclose(inner[active], want[active], rtol=0, atol=1e-6 * voxel):
        bad.append("band values differ (max |diff| %g)"
                   % np.abs(inner[active] - want[active]).max())
    outside = ~active
    sign_ok = np.array_equal(inner[outside] < 0, phi[outside] < 0)
    mag_ok = np.all(np.abs(np.abs(inner[outside]) - bg) <= 1e-7)
    if not (sign_ok and mag_ok):
        bad.append("inactive voxels are not +-background with phi's sign")
    # Active values only where the band is (OpenVDB: the active mask).
    mask = np.zeros(n, bool)
    for it in g.citerOnValues():
        lo, hi = it.min, it.max
        mask[lo[0]:hi[0] + 1, lo[1]:hi[1] + 1, lo[2]:hi[2] + 1] = True
    if not np.array_equal(mask, active):
        bad.append("active mask is not the band |phi| < 3")
    diff = np.abs(inner[active] - want[active]).max() if active.any() else 0.0
    return bad, diff


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("uni", help="folder of phi_####.uni: what was meant")
    ap.add_argument("vdb", help="folder of the .vdb frames")
    ap.add_argument("--sparse", action="store_true")
    ap.add_argument("--half", action="store_true")
    ap.add_argument("--voxel", type=float, help="voxel size (default 2 / longest axis)")
    ap.add_argument("--origin", help="sparse: the domain's low corner X,Y,Z")
    a = ap.parse_args()
    unis = sorted(f for f in os.listdir(a.uni) if f.startswith("phi_") and f.endswith(".uni"))
    vdbs = sorted(f for f in os.listdir(a.vdb) if f.endswith(".vdb"))
    if len(unis) != len(vdbs) or not unis:
        print("%d .uni frames but %d .vdb frames" % (len(unis), len(vdbs)))
        return 1
    print("pyopenvdb (OpenVDB %s): %d frames of %s against %s"
          % (".".join(map(str, vdb.LIBRARY_VERSION)), len(vdbs), a.vdb, a.uni))
    failed = 0
    worst = 0.0
    for u, v in zip(unis, vdbs):
        phi = read_uni(os.path.join(a.uni, u))
        voxel = a.voxel or 2.0 / max(phi.shape)
        grids, _ = vdb.readAll(os.path.join(a.vdb, v))
        if len(grids) != 1:
            print("%s: %d grids, expected 1" % (v, len(grids)))
            failed += 1
            continue
        if a.sparse:
            low = ([float(x) for x in a.origin.split(",")] if a.origin
                   else [-0.5 * k * voxel for k in phi.shape])
            bad, diff = check_sparse(grids[0], phi, a.half, voxel, low)
        else:
            bad, diff = check_dense(grids[0], phi, a.half, voxel)
        worst = max(worst, float(diff))
        if bad:
            failed += 1
            print("%s: %s" % (v, "; ".join(bad)))
    g = grids[0]
    print("last frame: grid %r, class %r, %s, background %g, voxel %g, active %d, leaves %d, "
          "compression %r" % (g.name, g.gridClass, "half" if g.saveFloatAsHalf else "float",
                              g.background, g.transform.voxelSize()[0], g.activeVoxelCount(),
                              g.leafCount(), dict(g.metadata).get("file_compression")))
    print("max |vdb - expected| over the frames: %g (file units; expected: the .uni,"
          " rounded to half with --half)" % worst)
    print("RESULT: %d of %d frames match" % (len(vdbs) - failed, len(vdbs)))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
