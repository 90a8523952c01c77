"""Worker processes of `cloth_env.data.shard_pool` do not outlive their parent, even one killed with SIGKILL
(which no handler sees): orphaned workers would keep a core busy and go on writing their shard."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads processes from /proc (Linux)")

DRIVER = textwrap.dedent("""
    import os, sys, time
    from pathlib import Path
    from tqdm import tqdm
    from cloth_env.data.shard_pool import ShardJob, run_shards

    def init(pid_dir, progress):
        Path(pid_dir, str(os.getpid())).write_text("")

    def slow_job(job):
        time.sleep(job.count)  # a shard that takes far longer than the test
        return job.count

    if __name__ == "__main__":
        jobs = [ShardJob(0, k, 60) for k in range(2)]
        run_shards(jobs, slow_job, 2, init, (sys.argv[1],), tqdm(disable=True), lambda job, result: None)
""")


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, killed but not yet reaped by a non-reaping init, counts as gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return False
    return stat.rsplit(")", 1)[1].split()[0] not in ("Z", "X")


def _parent_of(pid: int) -> int:
    stat = Path(f"/proc/{pid}/stat").read_text()
    return int(stat.rsplit(")", 1)[1].split()[1])


def _children(pid: int) -> set[int]:
    """Live child processes of ``pid`` (``/proc/<pid>/task/*/children``; no psutil needed)."""
    found = set()
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            found.update(int(c) for c in (task / "children").read_text().split())
        except OSError:
            pass
    return {c for c in found if _alive(c)}


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except OSError:
        return ""


def _wait(condition, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.05)


def _kill_and_check(parent: subprocess.Popen, workers: set[int]) -> None:
    assert workers and all(_parent_of(w) == parent.pid for w in workers)
    parent.send_signal(signal.SIGKILL)
    parent.wait(timeout=10)
    try:
        _wait(lambda: not any(_alive(w) for w in workers), 5.0, "the workers to exit")
    finally:
        for w in workers:  # never leave one behind, whatever the outcome
            if _alive(w):
                os.kill(w, signal.SIGKILL)


def test_run_shards_workers_exit_when_their_parent_is_killed(tmp_path):
    script, pid_dir = tmp_path / "driver.py", tmp_path / "pids"
    script.write_text(DRIVER)
    pid_dir.mkdir()
    parent = subprocess.Popen([sys.executable, str(script), str(pid_dir)], cwd=Path(__file__).resolve().parents[2])
    try:
        _wait(lambda: len(list(pid_dir.iterdir())) == 2 or parent.poll() is not None, 30, "two initialised workers")
        assert parent.poll() is None, "the driver ended early"
        workers = {int(p.name) for p in pid_dir.iterdir()}
        assert workers <= _children(parent.pid)
        _kill_and_check(parent, workers)
    finally:
        if parent.poll() is None:
            parent.kill()


def test_sigkill_of_clothlift_generate_leaves_no_worker(tmp_path):
    """The user's case: ``clothlift generate --workers 2`` killed hard; its simulator workers end with it, both
    while they start (importing MuJoCo) and while they simulate."""
    out = tmp_path / "data"
    parent = subprocess.Popen([sys.executable, "-m", "clothlift.cli", "generate", "--out", str(out), "--samples", "4",
                               "--shard-size", "2", "--workers", "2", "--seed", "0", "--no-progress"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        def workers() -> set[int]:
            return {c for c in _children(parent.pid) if "multiprocessing.spawn" in _cmdline(c)}

        _wait(lambda: len(workers()) == 2 or parent.poll() is not None, 30, "two generate workers")
        assert parent.poll() is None, "generate ended before its workers started"
        time.sleep(4.0)  # let them get past start-up into the simulation
        running = workers()
        assert len(running) == 2
        _kill_and_check(parent, running)
    finally:
        if parent.poll() is None:
            parent.kill()


def test_exit_with_parent_polling_fallback_without_prctl(tmp_path):
    """Where ``prctl`` is missing (not Linux), the polling thread alone ends an orphaned child."""
    child = ("import os, sys, time\n"
             "sys.platform = 'darwin'  # take the path without prctl\n"
             "from cloth_env.data.shard_pool import exit_with_parent\n"
             "exit_with_parent(os.getppid(), poll_s=0.1)\n"
             "open(sys.argv[1], 'w').write(str(os.getpid()))\n"
             "time.sleep(60)\n")
    middle = ("import subprocess, sys, time\n"
              f"subprocess.Popen([sys.executable, '-c', {child!r}, sys.argv[1]])\n"
              "time.sleep(60)\n")
    pid_file = tmp_path / "child.pid"
    parent = subprocess.Popen([sys.executable, "-c", middle, str(pid_file)], cwd=Path(__file__).resolve().parents[2])
    try:
        _wait(lambda: pid_file.exists() and pid_file.read_text(), 30, "the child to start")
        _kill_and_check(parent, {int(pid_file.read_text())})
    finally:
        if parent.poll() is None:
            parent.kill()


def test_ctrl_c_to_clothlift_generate_is_one_line_and_stops_its_workers(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group: the parent reports it in one line and exits 130;
    the workers (which ignore SIGINT) print nothing and end with the pool."""
    # clothlift as in a terminal: SIGINT raises KeyboardInterrupt even where the test runner's SIGINT is ignored
    # (background jobs inherit SIG_IGN, which Python then keeps)
    clothlift = ("import runpy, signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
                 "runpy.run_module('clothlift.cli', run_name='__main__', alter_sys=True)")
    parent = subprocess.Popen([sys.executable, "-c", clothlift, "generate", "--out", str(tmp_path / "data"),
                               "--samples", "40", "--shard-size", "10", "--workers", "2", "--no-progress"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        def workers() -> set[int]:
            return {c for c in _children(parent.pid) if "multiprocessing.spawn" in _cmdline(c)}

        _wait(lambda: len(workers()) == 2 or parent.poll() is not None, 30, "two generate workers")
        running = workers()
        time.sleep(2.0)  # into their start-up (imports, MuJoCo)
        os.killpg(parent.pid, signal.SIGINT)
        err = parent.communicate(timeout=30)[1]
        assert parent.returncode == 130 and err == "clothlift: interrupted\n", err
        _wait(lambda: not any(_alive(w) for w in running), 10.0, "the workers to exit")
    finally:
        if parent.poll() is None:
            parent.kill()
