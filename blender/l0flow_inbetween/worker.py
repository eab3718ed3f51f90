"""The operators' long parts (registrations and the caches they write), off Blender's main
thread: plain objects the modal operators poll, that touch no ``bpy``.

The solve runs in the l0flow library with the interpreter released, so Blender's panels
and timers keep running; progress comes back through the library's progress callback,
which is also where a cancel request stops the solve."""

from __future__ import annotations

import threading


class Cancelled(Exception):
    """Raised in the solve's progress callback when the user pressed Esc."""


class _Job:
    """Calls ``write(*args, progress=callback)`` in a thread; ``message``, ``progress``,
    ``error``, ``cancelled`` and ``report`` say how it goes. A subclass says what a
    progress tick means (``_tick``, under the lock)."""

    _name = "l0flow"

    def __init__(self, write, *args):
        self._write = write
        self._args = args
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._thread: threading.Thread | None = None
        self.message = "starting"
        self.progress = 0.0
        self.error: str | None = None
        self.cancelled = False
        self.report = None
        self._registration = 0
        self._last_level = -1

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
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
                # The next registration has started.
                self._registration += 1
            self._last_level = level
            self._tick(level, iteration, error)

    def _tick(self, level: int, iteration: int, error: float) -> None:
        raise NotImplementedError

    def _run(self) -> None:
        try:
            self.report = self._write(*self._args, progress=self._on_progress)
            with self._lock:
                self.message, self.progress = "written", 1.0
        except BaseException as e:  # a PanicException is not an Exception: report it too
            with self._lock:
                if self._cancel.is_set():
                    self.cancelled = True
                    self.message = "cancelled"
                else:
                    self.error = str(e) or type(e).__name__


class InbetweenJob(_Job):
    """Writes the in-between cache of two takes (``l0flow.blender.Take``) in a thread."""

    _name = "l0flow in-between"

    def __init__(self, write_cache, take_a, take_b, alpha: float, cache: str):
        super().__init__(write_cache, take_a, take_b, alpha, cache)

    def _tick(self, level: int, iteration: int, error: float) -> None:
        which = "A → B" if self._registration == 0 else "B → A"
        self.message = (f"registering {which}: level {level + 1}, iteration {iteration}, "
                        f"error {error:.4f} %")
        self.progress = min(0.95, 0.45 * self._registration + 0.1 * (level + 1))


class SpacePointJob(_Job):
    """Builds the parameter space of baked takes and writes the cache of one point
    (``l0flow.blender.write_space_cache``) in a thread; a cancelled one leaves nothing."""

    _name = "l0flow space point"

    def __init__(self, write_cache, takes, at, cache: str):
        super().__init__(write_cache, takes, at, cache)
        n = len(takes)
        self._count = max(1, n * (n - 1))

    def _tick(self, level: int, iteration: int, error: float) -> None:
        # Registrations made before (a kept space) send nothing.
        k = min(self._registration, self._count - 1)
        self.message = (f"building the space: a registration ({k + 1} of at most "
                        f"{self._count}), level {level + 1}, error {error:.4f} %")
        self.progress = min(0.95, (k + min(1.0, 0.25 * (level + 1))) / self._count)
