"""l0flow.Space against `l0flow space`: the same space, the same in-betweens, the same
errors. Three takes of the bundled droplets2d space at 32³ × 12 frames (quick)."""

import json
from pathlib import Path

import numpy as np
import pytest

import l0flow
from conftest import DATA, run_cli

FRAMES = (1, 12)
TAKES = {
    (0, 0): DATA / "droplets" / "A",
    (1, 0): DATA / "droplets" / "B",
    (0, 1): DATA / "droplets2d" / "s0_h1",
}


@pytest.fixture(scope="module")
def space(tmp_path_factory):
    out = tmp_path_factory.mktemp("space") / "sp"
    return l0flow.Space.build(out, TAKES, frames=FRAMES)


def test_build_records_the_takes_and_registrations(space):
    assert space.complete and space.layout == "triangulation"
    assert space.points == [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0)]
    rec = json.loads((Path(space.path) / "space.json").read_text())
    assert rec["registrations"] == 6 and len(rec["flows"]) == 6
    assert "3 takes" in repr(space)


def test_weights_are_barycentric(space):
    w = space.weights((0.25, 0.5))
    assert w.dtype == np.float32 and np.allclose(w, [0.25, 0.25, 0.5]) and abs(w.sum() - 1) < 1e-6


def test_in_memory_equals_the_cli(space, tmp_path):
    at = (0.25, 0.5)
    mine = space.at(at)
    assert mine.dtype == np.float32 and mine.shape == (12, 32, 32, 32)
    run_cli("space", "at", space.path, "--at", "0.25,0.5", "-o", tmp_path, "--frames", "1..12")
    cli = l0flow.load(tmp_path / "at_0.25_0.50" / "data")
    assert np.array_equal(mine, cli)
    # out= writes what the CLI writes, and returns its report.
    report = space.at(at, out=tmp_path / "py", frames=FRAMES)
    assert report["points"][0]["weights"] == pytest.approx([0.25, 0.25, 0.5])
    assert np.array_equal(l0flow.load(tmp_path / "py" / "at_0.25_0.50" / "data"), cli)


def test_a_takes_point_is_the_take_and_an_edge_the_pair(space):
    take = space.at((1, 0))
    assert np.array_equal(take, l0flow.load(TAKES[(1, 0)], frames=FRAMES))
    edge = space.at((0.5, 0.0))
    rec = json.loads((Path(space.path) / "space.json").read_text())
    flow = {(f["from"], f["to"]): l0flow.load_flow(Path(space.path) / f["file"]) for f in rec["flows"]}
    pair = l0flow.interpolate(TAKES[(0, 0)], TAKES[(1, 0)], flow[(0, 1)], flow[(1, 0)],
                              alpha=0.5, frames=FRAMES)
    assert np.array_equal(edge, pair)


def test_sheet_is_a_png(space, tmp_path):
    path = space.sheet(6, tmp_path / "sheet.png", points="2x2", scale=2)
    with open(path, "rb") as f:
        assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_bad_points_spaces_and_options_raise(space, tmp_path):
    with pytest.raises(ValueError, match="hull"):
        space.at((0.8, 0.8))
    with pytest.raises(ValueError, match="one or two"):
        space.at((0.1, 0.2, 0.3))
    with pytest.raises(TypeError):
        space.at("middle")
    with pytest.raises(FileNotFoundError, match="not a space"):
        l0flow.Space(tmp_path)
    with pytest.raises(ValueError, match="no-such-option|unexpected"):
        l0flow.Space.build(tmp_path / "x", TAKES, no_such_option=1)
    with pytest.raises(OSError):
        l0flow.Space.build(tmp_path / "y", {(0,): tmp_path / "missing", (1,): TAKES[(1, 0)]})
    assert not (tmp_path / "y" / "space.json").exists()


def test_a_builds_progress_callable_sees_each_registration_and_can_stop_it(tmp_path):
    line = {0.0: DATA / "droplets" / "A", 1.0: DATA / "droplets" / "B"}
    ticks = []
    l0flow.Space.build(tmp_path / "whole", line, progress=lambda *t: ticks.append(t))
    levels = [t[0] for t in ticks]
    # Two registrations: the level goes back to the coarsest once, when the second starts.
    assert sum(b < a for a, b in zip(levels, levels[1:])) == 1, levels
    assert all(isinstance(e, float) and e >= 0 for _, _, e in ticks)

    class Enough(Exception):
        pass

    def stop(level, iteration, error):
        raise Enough("stop")

    with pytest.raises(Enough):
        l0flow.Space.build(tmp_path / "stopped", line, progress=stop)
    rec = json.loads((tmp_path / "stopped" / "space.json").read_text())
    assert rec["complete"] is False and rec["flows"] == []
    # Built again, it goes on and ends as the whole one did.
    sp = l0flow.Space.build(tmp_path / "stopped", line)
    assert sp.complete
    assert np.array_equal(sp.at(0.5), l0flow.Space(tmp_path / "whole").at(0.5))
