"""Shared fixtures: the sidecar as a child process on a pty link, always killed at the end."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

SIM_DIR = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(SIM_DIR))

START_TIMEOUT_S = 20.0
STOP_TIMEOUT_S = 10.0


class SidecarProcess:
    """One `python -m symoflow_sim` child with its link and report paths."""

    def __init__(self, tmp: Path, extra: list[str]) -> None:
        self.link = tmp / "dxl"
        self.report_path = tmp / "report.json"
        # `--slcan` (test shorthand) puts the link on an SLCAN adapter instead of the
        # Dynamixel bus; a later --robot overrides the default op3.
        link_flag = "--dynamixel-pty"
        if "--zenoh" in extra:
            # No pty: the path is the ready file the zenoh bridge creates once it serves.
            link_flag = "--ready-file"
        elif "--slcan" in extra:
            extra = [x for x in extra if x != "--slcan"]
            link_flag = "--slcan-pty"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "symoflow_sim", "--robot", "op3", "--scene", "fixed",
             link_flag, str(self.link), "--report", str(self.report_path),
             "--duration-s", "60", *extra],
            cwd=SIM_DIR,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
        )
        deadline = time.monotonic() + START_TIMEOUT_S
        while not (self.link.is_symlink() or self.link.exists()):
            if self.proc.poll() is not None:
                raise RuntimeError(f"sidecar exited: {self.proc.communicate()[1].decode()}")
            if time.monotonic() > deadline:
                self.kill()
                raise TimeoutError("the sidecar did not publish its pty link")
            time.sleep(0.02)

    def stop(self) -> dict:
        """SIGTERM, wait, and return the JSON report."""
        self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(STOP_TIMEOUT_S)
        finally:
            self.kill()
        assert self.proc.returncode == 0, self.proc.stderr.read().decode() if self.proc.stderr else ""
        return json.loads(self.report_path.read_text())

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(STOP_TIMEOUT_S)


@pytest.fixture
def sidecar_factory(tmp_path):
    started: list[SidecarProcess] = []

    def start(*extra: str) -> SidecarProcess:
        d = tmp_path / f"s{len(started)}"
        d.mkdir()
        s = SidecarProcess(d, list(extra))
        started.append(s)
        return s

    yield start
    for s in started:
        s.kill()


@pytest.fixture
def lock_step_sidecar(sidecar_factory):
    return sidecar_factory("--lock-step")
