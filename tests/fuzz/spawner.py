"""Starts commands for the fuzz oracle and measures them: run as a small process of its own.

The peak resident memory of a child (``ru_maxrss`` from ``os.wait4``) starts at the size of the
process it was forked from: a campaign process holding mutants in memory would inflate every
measurement. This script imports nothing but the standard library, so the commands it starts
are measured from a few megabytes. It reads one JSON request per line on stdin::

    {"argv": [...], "cwd": "...", "env": {...}, "timeout_s": 60, "address_space": 2147483648}

runs the command (``resource.setrlimit`` of the address space in ``preexec_fn``, stdout and
stderr to ``cwd``), and answers one JSON line: ``{"status": int or null (killed at the
timeout), "rss": bytes, "seconds": float}``.
"""
import json
import os
import resource
import subprocess
import sys
import time


def _run(request: dict) -> dict:
    limit = int(request["address_space"])

    def limits():
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
        resource.setrlimit(resource.RLIMIT_CORE, (0, 0))

    cwd = request["cwd"]
    started = time.monotonic()
    with open(os.path.join(cwd, "stdout.txt"), "wb") as out, open(os.path.join(cwd, "stderr.txt"), "wb") as err:
        process = subprocess.Popen(request["argv"], cwd=cwd, stdout=out, stderr=err, stdin=subprocess.DEVNULL,
                                   env=request["env"], preexec_fn=limits, start_new_session=True)
        status = None
        while True:
            pid, wait_status, usage = os.wait4(process.pid, os.WNOHANG)
            if pid:
                status = os.waitstatus_to_exitcode(wait_status)
                break
            if time.monotonic() - started > float(request["timeout_s"]):
                os.killpg(process.pid, 9)  # the command and the processes it started
                _, _, usage = os.wait4(process.pid, 0)
                break
            time.sleep(0.02)
        process.returncode = -9 if status is None else status
    return {"status": status, "rss": usage.ru_maxrss * 1024, "seconds": time.monotonic() - started}


def main() -> None:
    for line in sys.stdin:
        if not line.strip():
            continue
        sys.stdout.write(json.dumps(_run(json.loads(line))) + "\n")
        sys.stdout.flush()


if __name__ == "__main__":
    main()
