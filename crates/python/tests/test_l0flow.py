"""The Python package against the CLI: the same flows, in-betweens and errors, bit for bit,
and every bad input as a Python exception naming the problem."""

import inspect
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import l0flow
from conftest import DATA, cli_path, npz_u, run_cli


# --- register ---------------------------------------------------------------------------


def test_register_from_paths_is_the_clis_flow(cli_flows, py_flows):
    (cab, cba), (pab, pba) = cli_flows, py_flows
    assert np.array_equal(pab.u, npz_u(cab))
    assert np.array_equal(pba.u, npz_u(cba))
    with open(cab.with_suffix(".json")) as f:
        cli_report = json.load(f)
    for key in ("final_error", "initial_error", "pieces", "params", "dims"):
        assert pab.report[key] == cli_report[key], key
    assert pab.shape == (32, 32, 32, 32) and pab.full_shape == pab.shape
    assert pab.u.shape == (4, 32, 32, 32, 32) and pab.u.dtype == np.float32


def test_register_from_arrays_is_the_same_flow(droplets, py_flows):
    a, b, _ = droplets
    fa, fb = l0flow.load(a), l0flow.load(b)
    assert fa.shape == (32, 32, 32, 32) and fa.dtype == np.float32
    from_arrays = l0flow.register(fa, fb)
    assert np.array_equal(from_arrays.u, py_flows[0].u)
    # float64 in: cast to float32 first, the same values.
    assert np.array_equal(l0flow.register(fa.astype(np.float64), fb).u, py_flows[0].u)
    assert "source" not in from_arrays.report  # no path to record


def test_keywords_are_the_clis_flags(droplets, tmp_path):
    a, b, _ = droplets
    kw = dict(method="l2", tol=0.05, max_residual_iters=2, project=False, levels=2)
    flow = l0flow.register(a, b, frames=(1, 8), **kw)
    run_cli("register", a, b, "-o", tmp_path / "f.npz", "--frames", "1..8", "--method", "l2",
            "--tol", "0.05", "--max-residual-iters", "2", "--no-project", "--levels", "2")
    assert np.array_equal(flow.u, npz_u(tmp_path / "f.npz"))
    assert flow.report["params"]["method"] == "l2"
    assert flow.report["params"]["tol"] == pytest.approx(0.05)


def test_signature_defaults_are_the_librarys():
    sig = inspect.signature(l0flow.register)
    defaults = l0flow._l0flow._default_params()
    for name, p in sig.parameters.items():
        if name in defaults and p.default is not None:
            want = defaults[name]
            assert p.default == pytest.approx(want) if isinstance(want, float) else p.default == want, name
    # Every CLI solver flag is a keyword.
    help_text = run_cli("register", "--help").stdout
    for name in sig.parameters:
        if name in ("source", "target", "progress", "frames"):
            continue
        flag = "--" + name.replace("_", "-")
        assert flag in help_text, flag
    assert "tol=0.02" in str(sig) and "method='l0'" in str(sig)
    assert "alpha=0.5" in str(inspect.signature(l0flow.interpolate))
    assert l0flow.register.__doc__ and "KeyboardInterrupt" in l0flow.register.__doc__


def test_flow_files_are_interchangeable(cli_flows, py_flows, tmp_path):
    cab, _ = cli_flows
    pab, _ = py_flows
    saved = pab.save(tmp_path / "mine.npz")
    assert Path(saved).exists() and (tmp_path / "mine.json").exists()
    with np.load(saved) as mine, np.load(cab) as theirs:
        assert sorted(mine.files) == sorted(theirs.files)
        for k in mine.files:
            assert np.array_equal(mine[k], theirs[k]), k
    back = l0flow.load_flow(cab)
    assert np.array_equal(back.u, pab.u)
    assert back.report["final_error"] == pab.report["final_error"]
    # The CLI reads the package's file.
    p = run_cli("error", DATA / "droplets/A", DATA / "droplets/B", "--flow", saved, "--json")
    assert json.loads(p.stdout)["error"] == pytest.approx(pab.report["final_error"], rel=1e-12)


# --- interpolate ------------------------------------------------------------------------


def test_interpolate_in_memory_is_the_clis(droplets, cli_flows, py_flows, tmp_path):
    a, b, _ = droplets
    cab, cba = cli_flows
    run_cli("interpolate", a, b, "--flow-ab", cab, "--flow-ba", cba, "--alpha", "0.25,0.5",
            "-o", tmp_path, "--format", "npy")
    got = l0flow.interpolate(a, b, *py_flows, alpha=[0.25, 0.5])
    assert isinstance(got, list) and len(got) == 2
    for al, arr in zip(("0.25", "0.50"), got):
        assert np.array_equal(arr, np.load(tmp_path / f"alpha_{al}.npy")), al
    one = l0flow.interpolate(l0flow.load(a), l0flow.load(b), cab, cba)  # alpha 0.5
    assert np.array_equal(one, got[1])
    # One-way, without keeping the volume, the scaled scheme: the CLI's flags.
    run_cli("interpolate", a, b, "--flow-ab", cab, "--alpha", "0.5", "-o", tmp_path / "s",
            "--format", "npy", "--scheme", "scaled", "--no-keep-volume")
    s = l0flow.interpolate(a, b, py_flows[0], scheme="scaled", keep_volume=False)
    assert np.array_equal(s, np.load(tmp_path / "s" / "alpha_0.50.npy"))


def test_interpolate_to_files_is_the_clis(droplets, cli_flows, py_flows, tmp_path):
    a, b, _ = droplets
    cab, cba = cli_flows
    run_cli("interpolate", a, b, "--flow-ab", cab, "--flow-ba", cba, "--alpha", "0.5",
            "-o", tmp_path / "cli")
    rep = l0flow.interpolate(a, b, *py_flows, alpha=0.5, out=tmp_path / "py")
    assert rep["alphas"][0]["alpha"] == 0.5 and rep["two_way"] is True
    cli_dir, py_dir = tmp_path / "cli/alpha_0.50/data", tmp_path / "py/alpha_0.50/data"
    names = sorted(p.name for p in cli_dir.iterdir())
    assert names == sorted(p.name for p in py_dir.iterdir()) and len(names) == 32
    assert np.array_equal(l0flow.load(cli_dir), l0flow.load(py_dir))
    # Frames for a farm: only those written, the same values.
    l0flow.interpolate(a, b, cab, cba, out=tmp_path / "part", output_frames=(3, 4))
    part = sorted(p.name for p in (tmp_path / "part/alpha_0.50/data").iterdir())
    assert part == ["phi_0003.uni", "phi_0004.uni"]
    assert np.array_equal(l0flow.load(tmp_path / "part/alpha_0.50/data"),
                          l0flow.load(py_dir)[2:4])


def test_numpy_round_trip(droplets, tmp_path):
    a, b, m = droplets
    fa, fb = l0flow.load(a, frames="1..12"), l0flow.load(b, frames="1..12")
    ab, ba = l0flow.register(fa, fb), l0flow.register(fb, fa)
    half = l0flow.interpolate(fa, fb, ab, ba, alpha=0.5)
    out = l0flow.save(tmp_path / "half.npy", half)
    assert np.array_equal(np.load(out), half)
    fm = l0flow.load(m, frames="1..12")
    l0flow.save(tmp_path / "m.npy", fm)
    mine = l0flow.error(tmp_path / "half.npy", fm)
    cli = json.loads(run_cli("error", tmp_path / "half.npy", tmp_path / "m.npy", "--json").stdout)
    assert mine["error"] == cli["error"] and mine["pieces"] == cli["pieces"]
    # The in-between is nearer the simulated take M than either input.
    assert mine["error"] < l0flow.error(fa, fm)["error"]
    assert mine["error"] < l0flow.error(fb, fm)["error"]
    # Blender layouts: the CLI reads what save writes, the same values.
    d = l0flow.save(tmp_path / "uni", half, like=a)
    assert Path(d) == tmp_path / "uni/data" and len(list(Path(d).glob("phi_*.uni"))) == 12
    assert np.array_equal(l0flow.load(tmp_path / "uni"), half)
    v = l0flow.save(tmp_path / "vdb", half, format="vdb")
    assert len(list(Path(v).glob("fluid_data_*.vdb"))) == 12
    assert np.allclose(l0flow.load(tmp_path / "vdb"), half, atol=1e-6)
    run_cli("info", tmp_path / "vdb")


def test_error_is_the_clis(droplets, cli_flows, py_flows):
    a, b, _ = droplets
    cab, _ = cli_flows
    cli = json.loads(run_cli("error", a, b, "--flow", cab, "--json").stdout)
    for got in (l0flow.error(a, b, cab), l0flow.error(a, b, py_flows[0]),
                l0flow.error(l0flow.load(a), l0flow.load(b), py_flows[0])):
        for k in ("error", "initial_error", "pieces", "initial_pieces", "dims", "unit"):
            assert got[k] == cli[k], k
    plain = l0flow.error(a, b)
    assert plain["error"] == cli["initial_error"] and plain["error"] > 10 * cli["error"]


# --- bad input --------------------------------------------------------------------------


def test_bad_arrays(droplets):
    a, _, _ = droplets
    fa = l0flow.load(a, frames="1..4")
    with pytest.raises(TypeError, match="int32"):
        l0flow.register(fa.astype(np.int32), fa)
    with pytest.raises(TypeError, match="NumPy array"):
        l0flow.register([1.0, 2.0], fa)
    with pytest.raises(ValueError, match="not 4D"):
        l0flow.register(fa[0], fa)
    with pytest.raises(ValueError, match="C-contiguous"):
        l0flow.register(np.asfortranarray(fa), fa)
    nan = fa.copy()
    nan[1, 2, 3, 4] = np.nan
    with pytest.raises(ValueError, match=r"target: holds NaN at \[t=1, z=2, y=3, x=4\]"):
        l0flow.register(fa, nan)
    with pytest.raises(ValueError, match="same size"):
        l0flow.register(fa, fa[:2].copy())
    with pytest.raises(ValueError, match="one size"):
        l0flow.interpolate(fa, fa[:2].copy(), l0flow.register(fa, fa))


def test_bad_options_give_the_clis_messages(droplets):
    a, b, _ = droplets
    cli = run_cli("register", a, b, "-o", "/tmp/never.npz", "--tol=-1", check=False)
    assert cli.returncode != 0
    with pytest.raises(ValueError) as e:
        l0flow.register(a, b, tol=-1.0)
    assert str(e.value) in cli.stderr
    with pytest.raises(ValueError, match="l3"):
        l0flow.register(a, b, method="l3")
    with pytest.raises(ValueError, match="backend"):
        l0flow.register(a, b, backend="tpu")
    with pytest.raises(TypeError):
        l0flow.register(a, b, no_such_option=1)
    with pytest.raises(ValueError, match="outside"):
        l0flow.interpolate(a, b, DATA / "none.npz", alpha=1.5)
    with pytest.raises(ValueError, match="grid"):
        l0flow.register(a, b, grid="16x16")


def test_bad_files(tmp_path, droplets):
    a, _, _ = droplets
    missing = tmp_path / "no_such_cache"
    with pytest.raises(FileNotFoundError, match=str(missing)):
        l0flow.load(missing)
    with pytest.raises(FileNotFoundError, match="no_such_cache"):
        l0flow.register(missing, a)
    bad = tmp_path / "bad.npy"
    bad.write_bytes(b"\x93NUMPY garbage")
    with pytest.raises(OSError, match="bad.npy"):
        l0flow.load(bad)
    bad_flow = tmp_path / "bad.npz"
    bad_flow.write_bytes(b"PK not a zip")
    with pytest.raises(OSError, match="bad.npz"):
        l0flow.load_flow(bad_flow)
    with pytest.raises(ValueError, match=r"\.npz"):
        l0flow.register(a, a, frames=(1, 2)).save(tmp_path / "flow.txt")
    with pytest.raises(OSError, match="does not exist"):
        l0flow.register(a, a, frames=(1, 2)).save(tmp_path / "nowhere" / "f.npz")


def test_no_gpu_is_a_backend_error(droplets):
    """With no Vulkan driver to find, backend="gpu" raises BackendError (in a child
    process, so that this one keeps its adapter)."""
    a, _, _ = droplets
    code = ("import l0flow, sys\n"
            "try:\n"
            f"    l0flow.register({str(a)!r}, {str(a)!r}, frames=(1, 2), backend='gpu')\n"
            "except l0flow.BackendError as e:\n"
            "    print('BackendError:', e); sys.exit(0)\n"
            "sys.exit(1)\n")
    env = dict(os.environ, VK_ICD_FILENAMES="/nonexistent.json", VK_DRIVER_FILES="/nonexistent.json",
               WGPU_BACKEND="vulkan")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "adapter" in p.stdout.lower() or "gpu" in p.stdout.lower()


# --- long work --------------------------------------------------------------------------


def test_ctrl_c_raises_keyboard_interrupt_and_the_next_solve_runs(droplets, tmp_path):
    a, b, _ = droplets
    sent = []

    def interrupt():
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    timer = threading.Timer(0.5, interrupt)
    timer.start()
    with pytest.raises(KeyboardInterrupt):
        l0flow.register(a, b, tol=1e-7, max_residual_iters=50)
    raised = time.monotonic()
    timer.join()
    assert sent and raised - sent[0] < 1.0, f"{raised - sent[0]:.2f} s after SIGINT"
    # Nothing was left half-done: the next solve runs to its end.
    f = l0flow.register(a, b, frames=(1, 4))
    assert f.report["final_error"] < f.report["initial_error"]


def test_the_gil_is_released_during_a_solve(droplets):
    a, b, _ = droplets
    ticks = []
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks.append(1)
            time.sleep(0.01)

    t = threading.Thread(target=count)
    t.start()
    start = len(ticks)
    l0flow.register(a, b, frames=(1, 16))
    during = len(ticks) - start
    stop.set()
    t.join()
    assert during >= 10, during


def test_progress_callable(droplets):
    a, b, _ = droplets
    seen = []
    l0flow.register(a, b, frames=(1, 16), progress=lambda *e: seen.append(e))
    assert seen and all(len(e) == 3 for e in seen)
    levels = [e[0] for e in seen]
    assert levels == sorted(levels) and levels[-1] >= 1
    assert any(e[1] >= 1 for e in seen)

    def boom(level, iteration, err):
        raise RuntimeError("stop here")

    with pytest.raises(RuntimeError, match="stop here"):
        l0flow.register(a, b, frames=(1, 8), progress=boom)


def test_progress_bar_writes_to_stderr_only(droplets):
    a, _, _ = droplets
    code = f"import l0flow; l0flow.register({str(a)!r}, {str(a)!r}, frames=(1, 4), progress=True)"
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    assert p.stdout == "" and "level" in p.stderr


def test_gpu_in_between_agrees_with_the_clis(droplets, cli_flows, tmp_path):
    """backend="gpu" (lavapipe in CI) gives the CLI's --backend gpu bytes."""
    a, b, _ = droplets
    cab, cba = cli_flows
    p = run_cli("interpolate", a, b, "--flow-ab", cab, "--flow-ba", cba, "--alpha", "0.5",
                "-o", tmp_path, "--format", "npy", "--backend", "gpu", check=False)
    if p.returncode != 0:
        if os.environ.get("L0FLOW_REQUIRE_GPU") == "1":
            pytest.fail(p.stderr)
        pytest.skip("no GPU adapter: " + p.stderr.strip())
    got = l0flow.interpolate(a, b, cab, cba, backend="gpu")
    assert np.array_equal(got, np.load(tmp_path / "alpha_0.50.npy"))


# --- the command ------------------------------------------------------------------------


def test_console_script_is_the_cli(tmp_path):
    exe = Path(sys.executable).parent / "l0flow"
    if not exe.exists():
        pytest.skip("the package's console script is not installed beside this Python")
    p = subprocess.run([str(exe), "--version"], capture_output=True, text=True)
    assert p.returncode == 0 and p.stdout.startswith("l0flow ")
    assert l0flow.__version__ in p.stdout
    p = subprocess.run([str(exe), "info", str(DATA / "droplets/A")], capture_output=True, text=True)
    assert p.returncode == 0 and "32" in p.stdout, p.stderr
    p = subprocess.run([str(exe), "register"], capture_output=True, text=True)
    assert p.returncode == 2 and "Usage" in p.stderr


def test_type_stubs_match_the_module():
    pytest.importorskip("mypy")
    p = subprocess.run([sys.executable, "-m", "mypy.stubtest", "l0flow"], capture_output=True,
                       text=True)
    assert p.returncode == 0, p.stdout + p.stderr
