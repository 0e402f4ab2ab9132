"""Faults survived on the PX4 link, end to end: `sitl run --autopilot px4` as a user runs it, with
the autopilot (a PX4-contract double, tests/support/px4_double.py) as *its own process*, killed with
SIGKILL mid-flight or frozen with SIGSTOP (a hung PX4 that keeps its socket open) and replaced by
a new boot.

tests/e2e/test_px4_bridge.py already covers, in process: a clean close and a new boot with
`--on-reconnect reset|keep`, an RST while booting / in lockstep / mid-frame, and a diagnosed stall
that resumes. What this file adds: the real process and signals, the report on the emulator's
stderr and in its recording, a new PX4 preempting a *hung* one (the preempt path, untested
before), how quickly it is served however long the old one has hung, and the recording of all of
it intact after SIGINT (`rerun rrd verify`).
"""

from __future__ import annotations

import logging
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from paths import SUPPORT
from ports import free_px4_instance
from processes import SERVER_START_S, Lines
from px4_double import DT_US, PX4_HOME, Px4Double
from px4_rig import Rig, last_truth_alt
from waits import wait_for

from sitl.viz.readback import read_rrd

HOME_ALT_MM = PX4_HOME[2] * 1000.0


def _fields(line: str) -> dict[str, int]:
    """`sensors N t=… first=… alt_mm=… replies R` → numbers."""
    words = line.split()
    out = {"sensors": int(words[1]), "replies": int(words[-1])}
    for w in words[2:-2]:
        k, v = w.split("=")
        out[k] = int(v)
    return out


def px4_process(port: int, *, climb: bool, system_id: int) -> tuple[subprocess.Popen[str], Lines]:
    args = [sys.executable, str(SUPPORT / "lossy_proxy.py"), "px4", str(port), "--system-id", str(system_id)]
    if climb:
        args += ["--climb-after-us", "0"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    return proc, Lines(proc.stdout)


@pytest.fixture
def emulator(request: pytest.FixtureRequest, tmp_path: Path) -> Iterator[dict]:
    """`sitl run --autopilot px4` on a free instance, recording to a file; SIGINT at teardown if alive."""
    on_reconnect = getattr(request, "param", "reset")
    instance = free_px4_instance(1, low=120, high=240)
    rrd = tmp_path / "px4.rrd"
    proc = subprocess.Popen(
        [sys.executable, "-m", "sitl.cli", "run", "--autopilot", "px4", "--instance", str(instance),
         "--speed", "max", "--stall-timeout", "0.3", "--on-reconnect", on_reconnect, "--rerun", f"save:{rrd}"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    rig = {"proc": proc, "port": 4560 + instance, "system_id": instance + 1, "rrd": rrd, "mode": on_reconnect,
           "out": Lines(proc.stdout), "err": Lines(proc.stderr), "children": []}  # fmt: skip
    try:
        yield rig
    finally:
        for child in rig["children"]:
            if child.poll() is None:
                child.kill()
                child.wait(10)
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(10)


@pytest.mark.parametrize("emulator", ["reset", "keep"], indirect=True)
def test_px4_sigkilled_mid_flight_then_a_new_boot_resets_or_continues(emulator: dict) -> None:
    port, sid, err = emulator["port"], emulator["system_id"], emulator["err"]
    emulator["out"].wait(lambda s: "waits for PX4" in s, SERVER_START_S, "the emulator to listen")

    # 1. a PX4 that flies (armed, climbing) and is killed with SIGKILL: the kernel closes its socket
    first, first_out = px4_process(port, climb=True, system_id=sid)
    emulator["children"].append(first)
    line = first_out.wait(lambda s: s.startswith("sensors") and _fields(s)["alt_mm"] > HOME_ALT_MM + 1500, 60,
                          "the first PX4 to climb 1.5 m")  # fmt: skip
    killed_at = _fields(line)
    first.send_signal(signal.SIGKILL)
    assert first.wait(10) == -signal.SIGKILL
    gone = err.wait(lambda s: "waiting for the next connection" in s, 10, "the emulator to notice the dead PX4")
    assert "WARNING" in gone and "tcp peer 127.0.0.1:" in gone and "at sim t=" in gone
    died_at_us = int(gone.split("at sim t=")[1].split()[0])
    assert died_at_us >= killed_at["t"]
    assert emulator["proc"].poll() is None, "the emulator survives its autopilot"

    # 2. a new PX4 boot on the same port, without restarting the emulator
    with Px4Double(port, system_id=sid, name="second boot") as second:
        second.wait_sensors(200, timeout=20)
        second.check_timestamps()
        second.check_field_groups()
        second.check_imu_varies()
        alt = second.messages("HIL_STATE_QUATERNION")[0].msg.alt
        if emulator["mode"] == "reset":
            assert second.sensors[0].msg.time_usec == DT_US, "reset: sim time starts again"
            assert abs(alt - HOME_ALT_MM) <= 5, f"reset: back on the ground, truth alt {alt} mm"
            second.check_truth(at_rest=True)
        else:
            assert second.sensors[0].msg.time_usec > died_at_us - DT_US, "keep: sim time goes on"
            assert alt > HOME_ALT_MM + 1000, f"keep: still up there (falling, disarmed), truth alt {alt} mm"
    err.wait(lambda s: "reset to its initial state" in s or "connected" in s, 10, "the second session logged")
    _end_and_verify(emulator, sessions=2)


def test_a_hung_px4_is_reported_then_preempted_by_a_new_boot(emulator: dict) -> None:
    """SIGSTOP: the socket stays open and silent (no FIN, no RST). The emulator reports the stall
    (who, for what, since when), keeps serving, and hands the port to the next boot."""
    port, sid, err = emulator["port"], emulator["system_id"], emulator["err"]
    emulator["out"].wait(lambda s: "waits for PX4" in s, SERVER_START_S, "the emulator to listen")
    hung, hung_out = px4_process(port, climb=True, system_id=sid)
    emulator["children"].append(hung)
    line = hung_out.wait(lambda s: s.startswith("sensors") and _fields(s)["sensors"] >= 500, 60, "500 sensors")
    hung.send_signal(signal.SIGSTOP)
    stall = err.wait(lambda s: "lockstep stalled" in s, 10, "the stall report")
    assert "waits for HIL_ACTUATOR_CONTROLS with time_usec ≥" in stall and "of wall time" in stall
    assert "Last sent: HIL_SENSOR" in stall and "Last received: HIL_ACTUATOR_CONTROLS" in stall
    assert "Still serving" in stall
    frozen_at = int(stall.split("frozen at ")[1].split()[0])
    assert frozen_at >= _fields(line)["t"]
    # hung for a while: the report repeats (at growing intervals: 0.3 s, then 0.6 s later)
    wait_for(lambda: sum("lockstep stalled" in s for s in err.lines) >= 2, 10.0, "a repeated stall report")

    with Px4Double(port, system_id=sid, name="next boot") as nxt:
        t0 = time.monotonic()
        nxt.wait_sensors(100, timeout=10)
        served_after = time.monotonic() - t0
        nxt.check_timestamps()
        assert nxt.sensors[0].msg.time_usec == DT_US  # --on-reconnect reset
    err.wait(lambda s: "a new peer is waiting" in s and "ending the stalled session" in s, 5, "the preempt")
    assert served_after < 2.0, f"the new boot waited {served_after:.1f} s behind the hung one"
    hung.kill()
    hung.wait(10)
    _end_and_verify(emulator, sessions=2, stalls=True)


def _end_and_verify(emulator: dict, *, sessions: int, stalls: bool = False) -> None:
    """SIGINT (Ctrl-C) the emulator: exit 0, the summary, and a recording `rerun rrd verify` accepts."""
    proc: subprocess.Popen[str] = emulator["proc"]
    proc.send_signal(signal.SIGINT)
    assert proc.wait(60) == 0
    emulator["err"].join()
    err = emulator["err"].text()
    assert "Traceback" not in err, err[-3000:]
    assert f"{sessions} session(s)" in err
    assert "recording saved to" in err
    from rerun_cli import verify

    verify(emulator["rrd"])
    got = read_rrd(emulator["rrd"])
    t, _ = got.series("world/vehicle_0", "Transform3D:translation")
    assert len(t) > 300
    texts = [text for _, _, text in got.texts("events/vehicle_0")]
    if stalls:
        assert any("lockstep stalled" in x for x in texts), texts[:20]


# --- regression: a new boot is served promptly however long the old PX4 has hung ------------------
def test_preempt_is_prompt_after_a_long_stall(caplog: pytest.LogCaptureFixture) -> None:
    """The stalled session looked for a waiting peer only at its stall reports, whose intervals
    double (0.2, 0.4, 0.8, 1.6 … 30 s): a PX4 rebooting 3 s into a hang waited ≈ 3 s more, one
    rebooting after a minute up to 30 s. Now it is looked for at every wait once the stall is due.
    (Also: the new session logged "lockstep resumed" for the old session's stall.)"""
    caplog.set_level(logging.INFO, logger="sitl.link")
    rig = Rig()
    try:
        fleet = rig.fleet(stall_timeout_s=0.2)
        hung = rig.double(fleet, name="hung")
        hung.wait_sensors(100)
        hung.pause()
        time.sleep(6.4)  # reports at 0.2, 0.6, 1.4, 3.0, 6.2 s; the next would be at 12.6 s
        first_session_records = len(caplog.records)
        t0 = time.monotonic()
        nxt = rig.double(fleet, name="next")
        nxt.wait_sensors(50, timeout=15)
        waited = time.monotonic() - t0
        # the old behaviour waited ≈ 6 s (until the report due at 12.6 s); a slow busy machine
        # serves 50 steps in < 1 s (CI has shown single 0.75 s hiccups, hence the margin)
        assert waited < 3.5, f"the new boot was served {waited:.2f} s after connecting"
        wait_for(lambda: fleet.servers[0].stats.sessions == 2, 2, "a second session")
        assert last_truth_alt(nxt) == pytest.approx(HOME_ALT_MM, abs=5)
        # and the new session does not claim to have "resumed" the old one's stall (the first
        # session may have stalled and resumed on its own on a slow machine: that one is true)
        since = caplog.records[first_session_records:]
        assert not [r for r in since if "resumed" in r.getMessage()]
    finally:
        rig.close()
