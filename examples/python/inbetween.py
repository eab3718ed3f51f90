"""Two Blender takes in, the in-between at several weights out, as Blender caches.

    python examples/python/inbetween.py data/droplets/A data/droplets/B out/

Registers the takes both ways (the flows are kept in out/, so a second run with other
weights does not register again), makes the in-betweens, and writes each as a Blender UNI
cache folder out/alpha_0.50/data/phi_####.uni, numbered like take A's frames.
"""

import sys
from pathlib import Path

import l0flow


def main(a: str, b: str, out: str, alphas=(0.25, 0.5, 0.75)) -> None:
    out_dir = Path(out)
    out_dir.mkdir(parents=True, exist_ok=True)
    flows = []
    for src, tgt, name in ((a, b, "a2b.npz"), (b, a, "b2a.npz")):
        path = out_dir / name
        if path.exists():
            flows.append(l0flow.load_flow(path))
        else:
            flow = l0flow.register(src, tgt, progress=True)
            flow.save(path)
            flows.append(flow)
        print(f"{name}: {flows[-1].report['final_error']:.5f} % misaligned")
    takes = l0flow.interpolate(a, b, *flows, alpha=list(alphas))
    for alpha, phi in zip(alphas, takes):
        written = l0flow.save(out_dir / f"alpha_{alpha:.2f}", phi, like=a)
        print(f"alpha {alpha:.2f}: {written}")


if __name__ == "__main__":
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    main(*sys.argv[1:])
