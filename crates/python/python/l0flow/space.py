"""Parameter spaces: the take at any point between many takes of one scene.

A space is a folder that ``l0flow space build`` (or :meth:`Space.build`) makes from takes
at points of one or two parameters — a wedge along one, a grid or scattered takes over
two — holding every registration the in-betweens need. Any point inside the takes' hull
then gives an in-between in seconds::

    import l0flow
    sp = l0flow.Space.build("space", {(0, 0): "s0_h0", (1, 0): "s1_h0",
                                      (0, 1): "s0_h1", (1, 1): "s1_h1"})
    mid = sp.at((0.5, 0.5))                      # float32 (T, Z, Y, X), in cells
    sp.at((0.3, 0.7), out="points")              # points/at_0.30_0.70/data/phi_####.uni
    sp.sheet(16, "sheet.png", points="5x5")      # the in-betweens at frame 16

Every keyword is the command's flag of the same name (``l0flow space --help``), its
defaults and messages too; errors are the package's exceptions (``ValueError`` for a point
outside the hull, naming the hull; ``OSError`` for files).
"""

from __future__ import annotations

import json
import os
from typing import Any, Callable, Mapping, Sequence

import numpy as np
import numpy.typing as npt

from . import _l0flow as _core

_Point = float | Sequence[float]


def _point(p: _Point) -> list[float]:
    if isinstance(p, (int, float)):
        return [float(p)]
    if isinstance(p, (str, bytes)):
        raise TypeError(f"point: expected a number or a sequence of one or two, got {p!r}")
    try:
        values = [float(x) for x in p]
    except TypeError:
        raise TypeError(f"point: expected a number or a sequence of one or two, got {p!r}") from None
    if len(values) not in (1, 2):
        raise ValueError(f"point {tuple(values)}: a space has one or two parameters")
    return values


def _point_arg(p: _Point) -> str:
    return ",".join(repr(x) for x in _point(p))


def _flags(options: Mapping[str, Any]) -> list[str]:
    """Keywords as the CLI's flags: ``beta_t=0.02`` → ``--beta-t=0.02``, ``project=False``
    → ``--no-project``; None leaves the flag out."""
    out = []
    for k, v in options.items():
        flag = "--" + k.replace("_", "-")
        if v is None:
            continue
        if v is True:
            out.append(flag)
        elif v is False:
            out.append("--no-" + k.replace("_", "-"))
        elif isinstance(v, (tuple, list)):
            out.append(f"{flag}={'x'.join(str(x) for x in v)}")
        else:
            out.append(f"{flag}={v!r}" if isinstance(v, float) else f"{flag}={v}")
    return out


def _choices(scheme: str | None, backend: str | None, frames: Any, sanitize: bool) -> list[str]:
    """The flags every ``space`` command shares, for the keywords given."""
    out = []
    if scheme is not None:
        out.append(f"--scheme={scheme}")
    if backend is not None:
        out.append(f"--backend={backend}")
    if frames is not None:
        out.append(f"--frames={_frames(frames)}")
    if sanitize:
        out.append("--sanitize")
    return out


def _frames(frames: tuple[int, int] | str) -> str:
    if isinstance(frames, str):
        return frames
    first, last = frames
    return f"{int(first)}..{int(last)}"


class Space:
    """A built parameter space (the folder ``space build`` made)."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = os.fspath(path)
        manifest = os.path.join(self.path, "space.json")
        try:
            with open(manifest) as f:
                record = json.load(f)
        except FileNotFoundError:
            raise FileNotFoundError(
                f"{manifest}: not a space (build one with l0flow.Space.build or "
                "`l0flow space build`)"
            ) from None
        except ValueError as e:
            raise ValueError(f"{manifest}: not a space.json ({e})") from None
        self._record = record
        #: The takes' points, in the order they were given.
        self.points: list[tuple[float, ...]] = [tuple(t["at"]) for t in record["takes"]]
        #: The takes' paths.
        self.takes: list[str] = [t["path"] for t in record["takes"]]
        #: The scheme for points between three or more takes.
        self.scheme: str = record["scheme"]
        #: ``line``, ``grid`` or ``triangulation`` (scattered takes).
        self.layout: str = record["layout"]
        #: The grid the takes were registered on (``--grid``), or None.
        self.grid: str | None = record.get("grid")
        #: Whether every registration is made.
        self.complete: bool = bool(record["complete"])

    def __repr__(self) -> str:
        return (f"Space({self.path!r}: {len(self.points)} takes on a {self.layout}, "
                f"scheme {self.scheme}{'' if self.complete else ', build unfinished'})")

    @classmethod
    def build(
        cls,
        out: str | os.PathLike[str],
        takes: Mapping[_Point, str | os.PathLike[str]] | Sequence[tuple[_Point, str | os.PathLike[str]]],
        *,
        scheme: str | None = None,
        backend: str | None = None,
        grid: str | Sequence[int] | None = None,
        frames: tuple[int, int] | str | None = None,
        sanitize: bool = False,
        progress: bool | Callable[[int, int, float], Any] = False,
        **register_options: Any,
    ) -> Space:
        """Registers every take onto every other (``l0flow space build``); a build that was
        stopped goes on at the registration it was making. ``takes`` maps each take's
        point (a number, or ``(s, h)``) to its path. ``register_options`` are ``l0flow
        register``'s solver options by keyword (``beta_t=0.02``, ``project=False``, …).
        ``progress``: ``True`` draws the CLI's bar; a callable receives ``(level,
        iteration, error)`` as each registration goes (its level falls back to 0 when the
        next one starts), and an exception it raises stops the build there, the
        registrations made kept."""
        items = takes.items() if isinstance(takes, Mapping) else takes
        args = ["build", "-o", os.fspath(out)]
        for p, path in items:
            args += ["--take", f"{_point_arg(p)}={os.fspath(path)}"]
        if grid is not None:
            args.append(f"--grid={grid if isinstance(grid, str) else 'x'.join(map(str, grid))}")
        args += _choices(scheme, backend, frames, sanitize)
        args += _flags(register_options)
        _core._space(args, progress=progress)
        return cls(out)

    def weights(self, point: _Point) -> npt.NDArray[np.float32]:
        """The weight of each take at ``point`` (linear, bilinear or barycentric)."""
        return np.asarray(_core._space_weights(self.path, _point(point)), dtype=np.float32)

    def at(
        self,
        point: _Point,
        *,
        out: str | os.PathLike[str] | None = None,
        format: str = "uni",
        scheme: str | None = None,
        keep_volume: bool = True,
        backend: str | None = None,
        output_frames: tuple[int, int] | str | None = None,
        frames: tuple[int, int] | str | None = None,
        sanitize: bool = False,
        progress: bool = False,
    ) -> Any:
        """The in-between at ``point``: a float32 array ``(T, Z, Y, X)``, or with ``out=``
        written as ``l0flow space at`` writes it (``out/at_0.30_0.70/`` in ``format``) and
        its report (``space_at.json``) returned. A take's own point is that take; a point
        between two takes is their pair in-between (``l0flow.interpolate``'s)."""
        if out is None:
            if format != "uni" or output_frames is not None:
                raise ValueError("format= and output_frames= choose how files are written: pass out= too")
            return _core._space_at(self.path, _point(point), scheme=scheme,
                                   keep_volume=keep_volume, backend=backend,
                                   frames=frames, sanitize=sanitize)
        args = ["at", self.path, "--at", _point_arg(point), "-o", os.fspath(out),
                f"--format={format}", "--keep-volume" if keep_volume else "--no-keep-volume"]
        if output_frames is not None:
            args.append(f"--output-frames={_frames(output_frames)}")
        args += _choices(scheme, backend, frames, sanitize)
        _core._space(args, progress=progress)
        name = "space_at.json"
        if output_frames is not None:
            first, last = _frames(output_frames).split("..")
            name = f"space_at_{int(first):04d}-{int(last):04d}.json"
        with open(os.path.join(os.fspath(out), name)) as f:
            return json.load(f)

    def sheet(
        self,
        frame: int,
        out: str | os.PathLike[str],
        *,
        points: str = "3x3",
        scale: int = 4,
        scheme: str | None = None,
        backend: str | None = None,
        progress: bool = False,
    ) -> str:
        """The grid of in-betweens at ``frame`` as a PNG (``l0flow space sheet``), the takes
        outlined; returns its path."""
        args = ["sheet", self.path, f"--frame={int(frame)}", f"--points={points}",
                f"--scale={int(scale)}", "-o", os.fspath(out)]
        args += _choices(scheme, backend, None, False)
        _core._space(args, progress=progress)
        return os.fspath(out)
