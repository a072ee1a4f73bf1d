"""Notification of new alerts: appended to the job's alerts file, and the job's alert command run.

The alert command is run once per alert (a shell command, in the spec's directory, the alert's
JSON on stdin and ``BELT_ID``, ``ALERT_LEVEL``, ``ALERT_CAUSE`` in its environment). An alert
whose command fails stays pending and is tried again on the next run.

Delivery is once per alert, whatever kills the job: the job marks each alert sent in a commit of
its own right after it was delivered (``on_sent``, :func:`pipelines.job.run_job`), so a kill
re-sends at most the one alert whose delivery it interrupted: its command may run twice, its
line is never written twice to the alerts file (an alert already in it is not appended again).
"""
from __future__ import annotations

import json
import os
import subprocess

from monitor.detection import alert_key
from pipelines.jobspec import JobSpec

__all__ = ["notify"]


def _already_written(path) -> set:
    """Keys of the alerts the alerts file holds (a torn last line, from a kill, is skipped)."""
    seen = set()
    if path is None or not path.exists():
        return seen
    for line in path.read_text(errors="replace").splitlines():
        try:
            seen.add(alert_key(json.loads(line)))
        except (ValueError, KeyError, TypeError):
            continue
    return seen


def notify(spec: JobSpec, alerts: list[dict], stream, on_sent=None) -> list[dict]:
    """Append new alerts to the alerts file and run the command for each; return those sent.

    ``on_sent(record)`` is called after each alert is delivered, before the next is started.
    """
    sent = []
    path = spec.alerts_file
    seen = _already_written(path)
    for record in alerts:
        key = alert_key(record)
        if path is not None and key not in seen:
            path.parent.mkdir(parents=True, exist_ok=True)
            torn = path.exists() and path.stat().st_size and path.read_bytes()[-1:] != b"\n"
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(("\n" if torn else "") + json.dumps(record, sort_keys=True) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
            seen.add(key)
        if spec.alert_command:
            env = dict(os.environ, BELT_ID=record["belt_id"], ALERT_LEVEL=record["level"], ALERT_CAUSE=record["cause"])
            cwd = spec.source.parent if spec.source is not None else None  # relative paths as in the spec
            proc = subprocess.run(spec.alert_command, shell=True, input=json.dumps(record), text=True, env=env,
                                  capture_output=True, cwd=cwd)
            if proc.returncode != 0:
                print(f"belt-monitor: alert command failed ({proc.returncode}) for {record['belt_id']} "
                      f"{record['level']}: {' '.join(proc.stderr.split())[:200]}; it will be retried next run", file=stream)
                continue
        sent.append(record)
        if on_sent is not None:
            on_sent(record)
    return sent
