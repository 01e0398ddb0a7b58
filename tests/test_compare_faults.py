"""`slass compare` under real faults of processes and disks: a second sweep on the same
``--out``, two processes writing one file, a full disk, a directory where a file should be,
a worker SIGKILLed mid-trial (local pool and Ray), the sweep itself SIGKILLed.
"""

from __future__ import annotations

import csv
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from compare_helpers import run

from slass_lab.experiments.compare import main as compare_main
from slass_lab.experiments.trials import TIMING_COLUMNS

PY = sys.executable
#: trials of ~0.5 s each: long enough to be caught mid-trial, short enough for 2 cores
GRID = ["--policies", "flocking", "--robots", "2", "--cycles", "150", "--no-progress"]


def rows(path: Path) -> list[tuple]:
    with open(path, newline="") as f:
        return [tuple((k, v) for k, v in r.items() if k not in TIMING_COLUMNS) for r in csv.DictReader(f)]


def sweep(argv: list[str], **kw) -> subprocess.Popen:
    """``slass compare ARGV`` as a real process (its own session, so a test can kill it alone)."""
    cmd = [PY, "-m", "slass_lab.cli", "compare", *argv]
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True, **kw
    )


def wait_for(predicate, timeout: float = 60.0, what: str = "condition"):
    deadline = time.time() + timeout
    while time.time() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


def alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state not in ("Z", "X")


def cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
    except OSError:
        return ""


def descendants(pid: int) -> list[int]:
    parents = {}
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                parents[int(d.name)] = int((d / "stat").read_text().rpartition(")")[2].split()[1])
            except (OSError, ValueError, IndexError):
                pass
    out, frontier = [], [pid]
    while frontier:
        kids = [p for p, pp in parents.items() if pp in frontier]
        out += kids
        frontier = kids
    return out


def pool_workers(pid: int) -> list[int]:
    return [p for p in descendants(pid) if "spawn_main" in cmdline(p) and alive(p)]


def trial_files(out: Path) -> list[Path]:
    return list((out / "trials").glob("*.csv")) if (out / "trials").is_dir() else []


def leftover_temp_files(out: Path) -> list[Path]:
    return [p for p in out.rglob("*") if p.name.endswith(".tmp")]


@pytest.fixture
def tmpfs(tmp_path):
    """``mount(size)``: a real small tmpfs (a disk that fills up); skipped where mounting is not allowed."""
    mounted = []

    def mount(size: str) -> Path:
        d = tmp_path / f"fs{len(mounted)}"
        d.mkdir()
        r = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(d)], capture_output=True)
        if r.returncode:
            pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")
        mounted.append(d)
        return d

    yield mount
    for d in mounted:
        subprocess.run(["umount", "-l", str(d)], check=False)


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """The uninterrupted sweep of 8 trials, in this process."""
    out = tmp_path_factory.mktemp("reference")
    assert compare_main(GRID + ["--trials", "8", "--workers", "1", "--out", str(out)]) == 0
    return out / "results.csv"


# ------------------------------------------------------------------ 6. one sweep per --out
def test_a_second_sweep_on_the_same_out_exits_2_naming_the_running_one(tmp_path, capsys):
    out = tmp_path / "out"
    first = sweep(GRID + ["--trials", "40", "--workers", "1", "--out", str(out)])
    try:
        wait_for(lambda: trial_files(out), what="the first sweep's first trial")
        code, _, err = run(GRID + ["--trials", "40", "--workers", "1", "--out", str(out)], capsys)
        assert code == 2 and "usage: slass compare" in err
        assert f"another sweep is running on it (pid {first.pid}" in err.splitlines()[-1]
    finally:
        os.killpg(first.pid, signal.SIGKILL)
        first.wait()
    # the kernel dropped the killed sweep's lock: the resume runs
    code, _, err = run(GRID + ["--trials", "3", "--workers", "1", "--out", str(out)], capsys)
    assert code == 0, err


WRITER = """
import sys
from pathlib import Path
from matplotlib.figure import Figure
from slass_lab.experiments.figures import _save
from slass_lab.experiments.storage import atomic_write_text
out = Path(sys.argv[1]); tag = sys.argv[2]
fig = Figure(figsize=(2, 2)); fig.add_subplot(1, 1, 1).plot([0, 1], [0, int(tag)])
for i in range(40):
    _save(fig, out / "fig.png")
    atomic_write_text(out / "summary.md", f"writer {tag} round {i}\\n" * 200)
"""


def test_two_processes_writing_the_same_files_never_collide(tmp_path):
    procs = [
        subprocess.Popen([PY, "-c", WRITER, str(tmp_path), tag], stderr=subprocess.PIPE, text=True) for tag in "12"
    ]
    errs = [p.communicate(timeout=120)[1] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], errs
    assert (tmp_path / "fig.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = (tmp_path / "summary.md").read_text().splitlines()
    assert len(text) == 200 and len(set(text)) == 1  # one writer's whole file, never a mix
    assert leftover_temp_files(tmp_path) == []


# ------------------------------------------------------------------ 6. disk full, I/O errors
def test_a_full_disk_leaves_no_temp_files_exits_1_and_resumes_when_freed(tmpfs, reference, capsys):
    disk = tmpfs("120k")  # room for about two trial files
    out = disk / "out"
    argv = GRID + ["--trials", "8", "--workers", "1", "--out", str(out)]
    code, _, err = run(argv, capsys)
    assert code == 1
    assert "No space left on device" in err and "Traceback" not in err
    assert leftover_temp_files(out) == []
    assert 1 <= len(trial_files(out)) < 8
    subprocess.run(["mount", "-o", "remount,size=8m", str(disk)], check=True)
    code, _, err = run(argv, capsys)
    assert code == 0, err
    assert rows(out / "results.csv") == rows(reference)


def test_a_directory_where_an_output_file_should_be_exits_1_naming_it(tmp_path, capsys):
    out = tmp_path / "out"
    (out / "results.csv" / "in-the-way").mkdir(parents=True)
    code, _, err = run(GRID + ["--trials", "2", "--workers", "1", "--out", str(out)], capsys)
    assert code == 1
    assert "Is a directory" in err and str(out / "results.csv") in err and "Traceback" not in err
    assert leftover_temp_files(out) == []
    assert len(trial_files(out)) == 2  # the finished trials are kept for the resume


# ------------------------------------------------------------------ 7. worker faults
def test_a_worker_sigkilled_mid_trial_costs_only_that_trial(tmp_path, reference):
    out = tmp_path / "out"
    proc = sweep(GRID + ["--trials", "8", "--workers", "2", "--out", str(out)])
    try:
        wait_for(lambda: trial_files(out), what="a first finished trial")
        victim = wait_for(lambda: pool_workers(proc.pid), what="a worker")[0]
        os.kill(victim, signal.SIGKILL)  # what the OOM killer does
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err
    assert f"worker pid {victim} was killed by signal 9 (SIGKILL)" in err and "retrying it in a fresh worker" in err
    assert rows(out / "results.csv") == rows(reference)


def test_sigkill_of_the_sweep_leaves_no_orphaned_workers(tmp_path):
    # trials of ~15-30 s (random never reaches the source; 500 cycles took ~7 s before the
    # faster kernels, ~2 s after): the workers are mid-trial when the sweep dies, so only
    # their parent watch (not a closed pipe at the trial's end) can stop them in time
    out = tmp_path / "out"
    argv = ["--policies", "random", "--robots", "3", "--cycles", "5000", "--trials", "4", "--no-progress"]
    proc = sweep(argv + ["--workers", "2", "--out", str(out)])
    workers: list[int] = []
    try:
        workers = wait_for(lambda: len(pool_workers(proc.pid)) == 2 and pool_workers(proc.pid), what="two workers")
        time.sleep(3.0)  # imports done, trials running
        assert trial_files(out) == []
        os.kill(proc.pid, signal.SIGKILL)  # the sweep alone, not its process group
        proc.wait()
        # they poll their parent every 0.5 s; 6 s leaves room for a loaded machine, and is
        # still well short of the trial a worker that did not watch would finish first
        wait_for(lambda: not any(alive(w) for w in workers), timeout=6, what="the orphaned workers to exit")
    finally:
        for w in workers:
            if alive(w):
                os.kill(w, signal.SIGKILL)
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)


@pytest.mark.slow
@pytest.mark.usefixtures("one_ray_cluster_at_a_time")
def test_ray_worker_sigkilled_mid_trial_is_retried(tmp_path, reference):
    pytest.importorskip("ray", reason="Ray is an optional extra (pip install 'slass[ray]')")
    out = tmp_path / "out"
    proc = sweep(GRID + ["--trials", "8", "--workers", "2", "--backend", "ray", "--out", str(out)])
    try:

        def running_task():
            return [p for p in descendants(proc.pid) if cmdline(p).startswith("ray::run_trial") and alive(p)]

        victim = wait_for(running_task, timeout=120, what="a Ray worker running a trial")[0]
        os.kill(victim, signal.SIGKILL)
        _, err = proc.communicate(timeout=180)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, err
    assert rows(out / "results.csv") == rows(reference)


def test_a_trial_whose_worker_keeps_dying_is_recorded_failed_after_bounded_attempts():
    from slass_lab.experiments.pool import run_pool
    from slass_lab.experiments.trials import TrialSpec, trial_seed

    spec = TrialSpec("random", 3, 0, trial_seed(0, 0), 500)  # ~2 s: the kills land mid-trial
    killed: list[int] = []

    def killer():
        while len(killed) < 2:
            for w in pool_workers(os.getpid()):
                if w not in killed:
                    time.sleep(0.5)
                    os.kill(w, signal.SIGKILL)
                    killed.append(w)
            time.sleep(0.05)

    t = threading.Thread(target=killer, daemon=True)
    t.start()
    (result,) = list(run_pool([spec], workers=1, max_attempts=2))
    t.join(timeout=5)
    assert len(killed) == 2
    assert result["spec"] == spec and result["error"].startswith("WorkerDied:")
    assert "killed by signal 9 (SIGKILL), 2 times" in result["error"]
