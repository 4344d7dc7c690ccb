"""Worker processes: a missing main guard is named before anything spawns, a worker's own
error reaches the caller, and killing the parent leaves no workers behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from factorasm.errors import FactorasmError
from factorasm.executors import WORKER_THREADS, make_executor

SCRIPT = """
import os, sys, time
from pathlib import Path
from factorasm.executors import make_executor

def task(folder, k):
    Path(folder, f"worker_{{k}}").write_text(str(os.getpid()))
    time.sleep({sleep})
    return k * k

{body}
"""
BODY = """
with make_executor("local", 2) as executor:
    print(sorted(result for _, result in executor.run(task, [(sys.argv[1], 0), (sys.argv[1], 1)])))
"""


def run_script(tmp_path: Path, guarded: bool, sleep: float = 0.0) -> subprocess.CompletedProcess:
    body = "if __name__ == '__main__':\n" + "".join(f"    {line}\n" for line in BODY.strip().splitlines()) \
        if guarded else BODY
    script = tmp_path / ("guarded.py" if guarded else "unguarded.py")
    script.write_text(SCRIPT.format(sleep=sleep, body=body))
    return subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True, text=True, timeout=120,
                          check=False)


def test_a_script_without_a_main_guard_is_told_how_to_fix_it_before_workers_start(tmp_path):
    done = run_script(tmp_path, guarded=False)
    assert done.returncode != 0
    assert "starts worker processes without a main guard" in done.stderr
    assert 'if __name__ == "__main__":' in done.stderr
    assert not list(tmp_path.glob("worker_*"))  # nothing ran
    guarded = run_script(tmp_path, guarded=True)
    assert guarded.returncode == 0, guarded.stderr
    assert guarded.stdout.strip() == "[0, 1]"


def _raise_value_error(k: int) -> int:
    raise ValueError(f"task {k} failed on purpose")


def test_a_workers_own_exception_reaches_the_caller():
    with make_executor("local", 2) as executor:
        results = dict(executor.run(_raise_value_error, [(0,), (1,)]))
    assert all(isinstance(r, ValueError) for r in results.values())
    assert str(results[1]) == "task 1 failed on purpose"


def _thread_settings() -> dict[str, str | None]:
    import numpy as np

    np.ones((4, 4)) @ np.ones((4, 4))  # BLAS loaded in the worker
    return {name: os.environ.get(name) for name in WORKER_THREADS}


def test_local_workers_start_with_one_blas_thread_unless_the_user_set_one(monkeypatch):
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    monkeypatch.setenv("MKL_NUM_THREADS", "3")  # the user's choice is kept
    with make_executor("local", 2) as executor:
        seen = [settings for _, settings in executor.run(_thread_settings, [(), ()])]
    assert seen == [{"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "3"}] * 2
    assert "OMP_NUM_THREADS" not in os.environ and "OPENBLAS_NUM_THREADS" not in os.environ  # the parent's restored
    assert os.environ["MKL_NUM_THREADS"] == "3"


def test_workers_do_not_outlive_a_killed_parent(tmp_path):
    script = tmp_path / "parent.py"
    script.write_text(SCRIPT.format(sleep=300, body="if __name__ == '__main__':\n" + "".join(
        f"    {line}\n" for line in BODY.strip().splitlines())))
    parent = subprocess.Popen([sys.executable, str(script), str(tmp_path)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 90
        while len(list(tmp_path.glob("worker_*"))) < 2:
            assert time.monotonic() < deadline and parent.poll() is None, "workers never started"
            time.sleep(0.2)
        workers = [int(p.read_text()) for p in tmp_path.glob("worker_*")]
        parent.send_signal(signal.SIGKILL)
        parent.wait(timeout=10)
        deadline = time.monotonic() + 15
        alive = workers
        while alive and time.monotonic() < deadline:
            time.sleep(0.2)
            alive = [pid for pid in workers if _alive(pid)]
        assert not alive, f"workers {alive} outlived their parent"
    finally:
        if parent.poll() is None:
            parent.kill()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie awaiting its reaper has exited
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def test_a_child_still_importing_the_script_cannot_start_workers(monkeypatch):
    import multiprocessing

    monkeypatch.setattr(multiprocessing.current_process(), "_inheriting", True, raising=False)
    with pytest.raises(FactorasmError, match="still importing the main script"):
        make_executor("local", 2).__enter__()
