"""The in-between's long part (the two registrations and the cache it writes), off
Blender's main thread: a plain object the modal operator polls, that touches no ``bpy``.

The solve runs in the l0flow library with the interpreter released, so Blender's panels
and timers keep running; progress comes back through the library's progress callback,
which is also where a cancel request stops the solve."""

from __future__ import annotations

import threading


class Cancelled(Exception):
    """Raised in the solve's progress callback when the user pressed Esc."""


class InbetweenJob:
    """Writes the in-between cache of two takes (``l0flow.blender.Take``) in a thread."""

    def __init__(self, write_cache, take_a, take_b, alpha: float, cache: str):
        self._write = write_cache
        self._args = (take_a, take_b, alpha, cache)
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self.message = "starting"
        self.progress = 0.0
        self.error: str | None = None
        self.cancelled = False
        self.report = None
        self._registrations = 0
        self._last_level = -1

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="l0flow in-between", daemon=True)
        self._thread.start()

    @property
    def done(self) -> bool:
        return self._thread is not None and not self._thread.is_alive()

    def cancel(self) -> None:
        self._cancel.set()

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    def _on_progress(self, level: int, iteration: int, error: float) -> None:
        if self._cancel.is_set():
            raise Cancelled("cancelled")
        with self._lock:
            if level < self._last_level:
                # The second registration has started.
                self._registrations += 1
            self._last_level = level
            which = "A → B" if self._registrations == 0 else "B → A"
            self.message = f"registering {which}: level {level + 1}, iteration {iteration}, error {error:.4f} %"
            self.progress = min(0.95, 0.45 * self._registrations + 0.1 * (level + 1))

    def _run(self) -> None:
        try:
            a, b, alpha, cache = self._args
            self.report = self._write(a, b, alpha, cache, progress=self._on_progress)
            with self._lock:
                self.message, self.progress = "written", 1.0
        except BaseException as e:  # a PanicException is not an Exception: report it too
            with self._lock:
                if self._cancel.is_set():
                    self.cancelled = True
                    self.message = "cancelled"
                else:
                    self.error = str(e) or type(e).__name__


class SpacePointJob:
    """Builds the parameter space of baked takes and writes the cache of one point
    (``l0flow.blender.write_space_cache``) in a thread; a cancelled one leaves nothing."""

    def __init__(self, write_cache, takes, at, cache: str):
        self._write = write_cache
        self._args = (takes, at, cache)
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        n = len(takes)
        self._count = max(1, n * (n - 1))
        self.message = "starting"
        self.progress = 0.0
        self.error: str | None = None
        self.cancelled = False
        self.report = None
        self._registration = 0
        self._last_level = -1

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="l0flow space point", daemon=True)
        self._thread.start()

    @property
    def done(self) -> bool:
        return self._thread is not None and not self._thread.is_alive()

    def cancel(self) -> None:
        self._cancel.set()

    def join(self, timeout: float | None = None) -> None:
        if self._thread is not None:
            self._thread.join(timeout)

    def _on_progress(self, level: int, iteration: int, error: float) -> None:
        if self._cancel.is_set():
            raise Cancelled("cancelled")
        with self._lock:
            if level < self._last_level:
                # The next registration has started (those made before send nothing).
                self._registration += 1
            self._last_level = level
            k = min(self._registration, self._count - 1)
            self.message = (f"building the space: a registration ({k + 1} of at most "
                            f"{self._count}), level {level + 1}, error {error:.4f} %")
            self.progress = min(0.95, (k + min(1.0, 0.25 * (level + 1))) / self._count)

    def _run(self) -> None:
        try:
            takes, at, cache = self._args
            self.report = self._write(takes, at, cache, progress=self._on_progress)
            with self._lock:
                self.message, self.progress = "written", 1.0
        except BaseException as e:  # a PanicException is not an Exception: report it too
            with self._lock:
                if self._cancel.is_set():
                    self.cancelled = True
                    self.message = "cancelled"
                else:
                    self.error = str(e) or type(e).__name__
