"""Headless Blender tests (PyPI ``bpy`` 4.2, CPython 3.11, NumPy < 2): run with
``python -m pytest tests/blender`` in a venv holding bpy and the l0flow package."""

import os
import sys

sys.path.insert(0, os.path.dirname(__file__))


def pytest_sessionfinish(session, exitstatus):
    # The mantaflow fix keeps objects alive that abort the interpreter's exit.
    import bpy_harness

    tr = session.config.pluginmanager.get_plugin("terminalreporter")
    if tr is not None:
        # The reporter's closing sections, which os._exit would skip.
        for section in ("summary_errors", "summary_failures", "short_test_summary",
                        "summary_stats"):
            getattr(tr, section, lambda: None)()
    bpy_harness.exit_now(int(exitstatus))
