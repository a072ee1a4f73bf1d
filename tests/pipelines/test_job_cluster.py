"""A job on a real dask cluster: ``dask scheduler`` and two ``dask worker`` processes on the loopback
interface; the store equals the local engine's, and a worker killed mid-run loses nothing."""
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from pipelines.engines import DaskEngine, EngineError
from pipelines.job import run_job
from pipelines.jobspec import load_job_spec
from tests.helpers import REPO
from tests.pipelines.jobdata import assert_same, job_with_files, snapshot, week_of_daily_files

DASK = Path(sys.executable).parent / "dask"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Cluster:
    address: str
    client: object
    processes: list

    def worker_pids(self) -> dict:
        """``{worker address: pid}`` of the live workers."""
        return self.client.run(os.getpid)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A scheduler and two single-threaded workers (no nanny: a killed worker stays dead)."""
    from distributed import Client

    logs = tmp_path_factory.mktemp("dask")
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
                              stdout=subprocess.DEVNULL, stderr=open(logs / "scheduler.log", "w"), cwd=REPO)]
    client = None
    try:
        for i in range(2):
            procs.append(subprocess.Popen(
                [DASK, "worker", address, "--host", "127.0.0.1", "--nthreads", "1", "--no-nanny", "--no-dashboard",
                 "--name", f"worker-{i}", "--local-directory", str(logs / f"worker-{i}")],
                stdout=subprocess.DEVNULL, stderr=open(logs / f"worker-{i}.log", "w"), cwd=REPO))
        client = Client(address, timeout="30s")
        client.wait_for_workers(2, timeout=60)
        yield Cluster(address, client, procs)
    finally:
        if client is not None:
            client.close()
        for p in reversed(procs):
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def days(tmp_path_factory):
    return week_of_daily_files(tmp_path_factory.mktemp("days"), days=4)


@pytest.fixture(scope="module")
def local(days, tmp_path_factory):
    """The reference: the same files on the local engine."""
    root = tmp_path_factory.mktemp("local")
    report = run_job(load_job_spec(job_with_files(root, days)), progress=False)
    assert report.new_alerts, "the reference raises alerts (b1 degums from day 3)"
    return snapshot(root / "store"), len(report.new_alerts)


def _job(root: Path, address: str, wait=True):
    cmd = [sys.executable, "-m", "monitor", "job", "run", str(root / "job.toml"), "--engine", "dask", "--scheduler",
           address, "--quiet"]
    if wait:
        return subprocess.run(cmd, capture_output=True, text=True, cwd=REPO, timeout=300)
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=REPO)


def _job_dir(tmp_path: Path, days) -> Path:
    job_with_files(tmp_path, days)
    return tmp_path


def test_a_job_on_the_cluster_gives_the_local_store(cluster, days, local, tmp_path):
    root = _job_dir(tmp_path, days)
    proc = _job(root, cluster.address)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert_same(local[0], snapshot(root / "store"))
    assert len((root / "sent.jsonl").read_text().splitlines()) == local[1]


def test_a_worker_killed_mid_run_loses_and_doubles_nothing(cluster, days, local, tmp_path):
    root = _job_dir(tmp_path, days)
    job = _job(root, cluster.address, wait=False)
    victim, deadline = None, time.monotonic() + 120
    while victim is None and job.poll() is None and time.monotonic() < deadline:
        busy = [w for w, keys in cluster.client.processing().items()
                if any(str(k).startswith("process_file") for k in keys)]
        if busy:
            victim = busy[0]
        else:
            time.sleep(0.01)
    assert victim is not None, "the job ended before a worker had a file to process"
    os.kill(cluster.worker_pids()[victim], signal.SIGKILL)
    out, err = job.communicate(timeout=300)
    # the scheduler gives the killed worker's tasks to the other one, or the job gives up in one line
    assert job.returncode == 0 and err == "" or job.returncode == 1 and err.count("\n") == 1 and \
        err.startswith("belt-monitor: ") and "Traceback" not in err, err
    rerun = _job(root, cluster.address)
    assert rerun.returncode == 0 and rerun.stderr == "", rerun.stderr
    assert_same(local[0], snapshot(root / "store"))
    sent = (root / "sent.jsonl").read_text().splitlines()
    assert len(sent) == len(set(sent)) == local[1]


def test_an_unreachable_scheduler_is_one_line():
    with pytest.raises(EngineError, match=r"cannot reach the dask scheduler at tcp://127\.0\.0\.1:\d+") as info:
        DaskEngine(f"tcp://127.0.0.1:{_free_port()}", connect_timeout_s=2)
    assert "\n" not in str(info.value)
