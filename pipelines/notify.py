"""Notification of new alerts: appended to the job's alerts file, and the job's alert command run.

The alert command is run once per alert (a shell command, in the spec's directory, the alert's
JSON on stdin and ``BELT_ID``, ``ALERT_LEVEL``, ``ALERT_CAUSE`` in its environment). An alert
whose command fails stays pending and is tried again on the next run.
"""
from __future__ import annotations

import json
import os
import subprocess

from monitor.detection import alert_key
from pipelines.jobspec import JobSpec

__all__ = ["notify"]

def notify(spec: JobSpec, alerts: list[dict], stream) -> list[dict]:
    """Append new alerts to the alerts file and run the command for each; return those sent."""
    sent = []
    path = spec.alerts_file
    seen = set()
    if path is not None and path.exists():
        for line in path.read_text().splitlines():
            if line.strip():
                a = json.loads(line)
                seen.add(alert_key(a))
    for record in alerts:
        key = alert_key(record)
        if path is not None and key not in seen:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "a", encoding="utf-8") as fh:
                fh.write(json.dumps(record, sort_keys=True) + "\n")
                fh.flush()
                os.fsync(fh.fileno())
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
    return sent
