"""`sitl import-log`: PX4 ULog and MAVLink tlog flights into Rerun, read back and compared with
what the logs hold (logs made here by tests/logfiles.py; nothing downloaded)."""

from __future__ import annotations

import io
import shutil
import struct
import subprocess
import sys

import numpy as np
import pyarrow as pa
import pytest
from logfiles import (
    ULOG_FIRST_SAMPLE_US,
    ULOG_START_US,
    Flight,
    ULogWriter,
    write_tlog,
    write_ulog,
)
from rerun.chunk import RrdReader

from sitl.model.state import euler_to_quaternion, quaternion_to_euler
from sitl.viz import importers
from sitl.viz.importers import (
    TIMELINE,
    LogImportError,
    events_path,
    import_log,
    main_import,
    plot_path,
    trail_path,
    vehicle_path,
)

pyulog = pytest.importorskip("pyulog")


# ------------------------------------------------------------------------------------- read-back


def read_rrd(path) -> dict[str, list[dict]]:
    """entity path → its rows ({column: value}, `sim_time` in ns), time-indexed rows in time order
    after the static ones."""
    entities: dict[str, list[dict]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        batch = chunk.to_record_batch()
        columns = {}
        for name in batch.schema.names:
            if name.startswith("rerun.controls"):
                continue
            column = batch.column(name)
            columns[name] = (column.cast(pa.int64()) if pa.types.is_duration(column.type) else column).to_pylist()
        rows = [dict(zip(columns, values, strict=True)) for values in zip(*columns.values(), strict=True)]
        entities.setdefault(chunk.entity_path, []).extend(rows)
    for rows in entities.values():
        rows.sort(key=lambda r: r.get(TIMELINE, -1))
    return entities


def column(rrd, path: str, component: str) -> tuple[np.ndarray, list]:
    """(times in s, values) of the time-indexed rows of `path` that carry `component`."""
    rows = [r for r in rrd[path] if TIMELINE in r and r.get(component)]
    return np.array([r[TIMELINE] for r in rows], dtype=np.int64) * 1e-9, [r[component] for r in rows]


def static(rrd, path: str, component: str):
    return next(r[component] for r in rrd[path] if TIMELINE not in r and component in r)


def scalars(rrd, i: int, quantity: str, source: str = "") -> tuple[np.ndarray, np.ndarray]:
    t, values = column(rrd, plot_path(i, quantity, source), "Scalars:scalars")
    return t, np.asarray(values, dtype=float)


def transform(rrd, i: int, component: str) -> tuple[np.ndarray, np.ndarray]:
    t, values = column(rrd, vehicle_path(i), f"Transform3D:{component}")
    return t, np.array([v[0] for v in values], dtype=float)


def events(rrd, i: int = 0) -> list[tuple[float, str, str]]:
    t, texts = column(rrd, events_path(i), "TextLog:text")
    _, levels = column(rrd, events_path(i), "TextLog:level")
    return [(ti, text[0], level[0]) for ti, text, level in zip(t, texts, levels, strict=True)]


f32 = np.float32


def assert_lla_close(lla: np.ndarray, written: np.ndarray) -> None:
    """Equal to the resolution of integer 1e-7 ° latitude and longitude and mm altitude."""
    np.testing.assert_allclose(lla[:, :2], written[:, :2], atol=0.6e-7, rtol=0)
    np.testing.assert_allclose(lla[:, 2], written[:, 2], atol=0.6e-3, rtol=0)


# ------------------------------------------------------------------------------------- ULog


def test_our_ulog_follows_the_published_format(tmp_path):
    """pyulog reads the test writer's file cleanly: every topic, field, info, parameter, string."""
    path = tmp_path / "flight.ulg"
    flight = write_ulog(path)
    ulog = pyulog.ULog(str(path))
    assert not ulog.file_corruption
    assert ulog.start_timestamp == ULOG_START_US
    assert ulog.msg_info_dict["sys_name"] == "PX4"
    assert ulog.msg_info_dict["ver_sw_release"] == 0x010E00FF
    assert ulog.msg_info_multiple_dict["perf_counter_preflight"] == [["a: 1 events", "b: 2 events"]]
    assert ulog.initial_parameters["SYS_AUTOSTART"] == 4001
    assert ulog.initial_parameters["MC_ROLLRATE_P"] == pytest.approx(0.15)
    assert [m.message for m in ulog.logged_messages] == ["Armed by external command"]
    assert ulog._sync_seq_cnt == flight.n // 25
    att = ulog.get_dataset("vehicle_attitude").data
    np.testing.assert_array_equal(att["timestamp"], ULOG_FIRST_SAMPLE_US + np.round(flight.t * 1e6))
    np.testing.assert_array_equal(np.stack([att[f"q[{k}]"] for k in range(4)], -1), flight.q.astype(f32))
    gps = ulog.get_dataset("vehicle_gps_position").data
    np.testing.assert_array_equal(gps["latitude_deg"], flight.lat[flight.gps_index])
    assert {d.name for d in ulog.data_list} == {
        "vehicle_attitude",
        "vehicle_local_position",
        "vehicle_angular_velocity",
        "actuator_outputs",
        "sensor_combined",
        "vehicle_gps_position",
        "vehicle_status",
    }


def trail_rows(rrd, i: int) -> tuple[np.ndarray, list[np.ndarray]]:
    t, strips = column(rrd, trail_path(i), "LineStrips3D:strips")
    return t, [np.asarray(s[0], dtype=float) for s in strips]


def check_trail(rrd, i: int, t_samples: np.ndarray, xyz: np.ndarray) -> None:
    """Rows every TRAIL_ROW_S; each strip the positions (one per TRAIL_POINT_S) up to its time."""
    t, strips = trail_rows(rrd, i)
    assert len(t) == pytest.approx((t_samples[-1] - t_samples[0]) / importers.TRAIL_ROW_S + 1, abs=1)
    for ti, strip in zip(t, strips, strict=True):
        j = int(np.flatnonzero(np.isclose(t_samples, ti, atol=1e-9))[0])
        np.testing.assert_array_equal(strip[-1], xyz[j].astype(f32))  # ends where the vehicle is
        assert len(strip) <= importers.TRAIL_S / importers.TRAIL_POINT_S + 1
    np.testing.assert_array_equal(strips[-1][0], xyz[0].astype(f32))  # a short flight: all of it


@pytest.mark.parametrize("gps", ["new", "old"])
def test_ulog_import_equals_the_log(tmp_path, gps):
    src, out = tmp_path / "flight.ulg", tmp_path / "flight.rrd"
    flight = write_ulog(src, gps=gps)
    summary = import_log(src, out, progress=False)
    assert summary.format == "ulog" and summary.vehicles == 1
    assert summary.counts["vehicle_attitude"] == flight.n
    assert summary.counts["vehicle_gps_position"] == len(flight.gps_index)
    rrd = read_rrd(out)
    t_expect = (ULOG_FIRST_SAMPLE_US - ULOG_START_US) * 1e-6 + flight.t  # timeline starts at the header's time

    assert static(rrd, "/world", "ViewCoordinates:xyz") == [[5, 3, 2]]  # FRD: x north, y east, z down
    t, xyz = transform(rrd, 0, "translation")
    np.testing.assert_allclose(t, t_expect, atol=1e-9)
    np.testing.assert_array_equal(xyz, flight.position.astype(f32))
    t, xyzw = transform(rrd, 0, "quaternion")
    np.testing.assert_allclose(t, t_expect, atol=1e-9)
    np.testing.assert_array_equal(xyzw, flight.q.astype(f32)[:, [1, 2, 3, 0]])  # wxyz → xyzw
    check_trail(rrd, 0, t_expect, flight.position)

    q32 = flight.q.astype(f32).astype(float)
    t, euler = scalars(rrd, 0, "attitude")
    np.testing.assert_allclose(t, t_expect, atol=1e-9)
    np.testing.assert_allclose(euler, np.degrees(quaternion_to_euler(q32)), atol=1e-12)
    np.testing.assert_allclose(euler, np.degrees(flight.euler), atol=1e-4)
    _, pos = scalars(rrd, 0, "position", "estimate")
    np.testing.assert_array_equal(pos, flight.position.astype(f32))
    _, alt = scalars(rrd, 0, "altitude", "estimate")
    np.testing.assert_array_equal(alt[:, 0], -flight.position[:, 2].astype(f32))
    _, vel = scalars(rrd, 0, "velocity", "estimate")
    np.testing.assert_array_equal(vel, flight.velocity.astype(f32))
    _, rates = scalars(rrd, 0, "body_rate", "estimate")
    np.testing.assert_allclose(rates, np.degrees(flight.rates.astype(f32).astype(float)), rtol=1e-15)
    t, outputs = scalars(rrd, 0, "actuators", "outputs")
    np.testing.assert_allclose(t, t_expect, atol=1e-9)
    np.testing.assert_array_equal(outputs, flight.outputs)  # noutputs = 4 channels, not 16
    _, gyro = scalars(rrd, 0, "body_rate", "imu")
    np.testing.assert_allclose(gyro, np.degrees(flight.gyro.astype(f32).astype(float)), rtol=1e-15)
    _, accel = scalars(rrd, 0, "accel", "imu")
    np.testing.assert_array_equal(accel, flight.accel.astype(f32))

    g = flight.gps_index
    lla_written = np.stack([flight.lat[g], flight.lon[g], flight.alt[g]], -1)
    t, lla = scalars(rrd, 0, "gps")
    np.testing.assert_allclose(t, t_expect[g], atol=1e-9)
    if gps == "new":  # float64 degrees and metres
        np.testing.assert_array_equal(lla, lla_written)
    else:  # 1e-7 degrees and millimetres
        assert_lla_close(lla, lla_written)
    _, status = scalars(rrd, 0, "gps", "status")
    np.testing.assert_array_equal(status, [[3, 12]] * len(g))
    _, gps_ned = scalars(rrd, 0, "position", "gps")  # about vehicle_local_position's ref_lat/lon/alt
    np.testing.assert_allclose(gps_ned, flight.position[g], atol=1e-6 if gps == "new" else 0.01)
    _, gps_alt = scalars(rrd, 0, "altitude", "gps")
    np.testing.assert_allclose(gps_alt[:, 0], -flight.position[g, 2], atol=1e-6 if gps == "new" else 0.001)
    _, gps_vel = scalars(rrd, 0, "velocity", "gps")
    np.testing.assert_array_equal(gps_vel, flight.velocity[g].astype(f32))

    log = events(rrd)
    t_arm = t_expect[flight.arm_index]
    assert (pytest.approx(t_expect[0]), "disarmed", "INFO") in log
    assert (pytest.approx(t_expect[0]), "mode POSCTL", "INFO") in log
    assert (pytest.approx(t_arm), "armed", "INFO") in log
    assert (pytest.approx(t_arm), "Armed by external command", "INFO") in log
    assert summary.duration_s == pytest.approx(t_expect[-1])
    assert static(rrd, plot_path(0, "position", "estimate"), "SeriesLines:names") == ["north m", "east m", "down m"]
    assert static(rrd, plot_path(0, "actuators", "outputs"), "SeriesLines:names") == [f"out {k} µs" for k in range(4)]


def test_ulog_instances_and_unpublished_rows(tmp_path):
    """A second actuator_outputs instance has its own series; rows with timestamp 0 are dropped;
    a topic we do not import is left out."""
    path, out = tmp_path / "two.ulg", tmp_path / "two.rrd"
    from logfiles import ACTUATOR_OUTPUTS, VEHICLE_LOCAL_POSITION

    with open(path, "wb") as f:
        w = ULogWriter(f, start_us=2_000_000)
        w.format("actuator_outputs", ACTUATOR_OUTPUTS)
        w.format("vehicle_local_position", VEHICLE_LOCAL_POSITION)
        w.format("cpuload", [("uint64_t", "timestamp", 0), ("float", "load", 0)])
        w.subscribe("actuator_outputs", 0)
        w.subscribe("actuator_outputs", 1)
        w.subscribe("vehicle_local_position")
        w.subscribe("cpuload")
        w.data("vehicle_local_position", {"timestamp": 0, "x": 99.0})  # never published
        for k in range(3):
            ts = 2_000_000 + 100_000 * k
            w.data("actuator_outputs", {"timestamp": ts, "noutputs": 2, "output": [1000 + k, 1100] + [0] * 14}, 0)
            w.data("actuator_outputs", {"timestamp": ts, "noutputs": 6, "output": [k] * 6 + [0] * 10}, 1)
            w.data("vehicle_local_position", {"timestamp": ts, "x": k, "y": 2 * k, "z": -k})
            w.data("cpuload", {"timestamp": ts, "load": 0.5})
    summary = import_log(path, out, progress=False)
    assert summary.counts == {"actuator_outputs": 3, "actuator_outputs/1": 3, "vehicle_local_position": 3}
    rrd = read_rrd(out)
    t, main = scalars(rrd, 0, "actuators", "outputs")
    np.testing.assert_allclose(t, [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(main, [[1000, 1100], [1001, 1100], [1002, 1100]])
    _, aux = scalars(rrd, 0, "actuators", "outputs_1")
    np.testing.assert_array_equal(aux, np.repeat([[0], [1], [2]], 6, axis=1))
    _, xyz = transform(rrd, 0, "translation")
    np.testing.assert_array_equal(xyz, [[0, 0, 0], [1, 2, -1], [2, 4, -2]])
    assert static(rrd, plot_path(0, "actuators", "outputs_1"), "SeriesLines:names") == [f"out {k} µs" for k in range(6)]


# ------------------------------------------------------------------------------------- tlog


def test_tlog_import_equals_the_log(tmp_path):
    src, out = tmp_path / "flight.tlog", tmp_path / "flight.rrd"
    flight = write_tlog(src)
    summary = import_log(src, out, progress=False)
    assert summary.format == "tlog" and summary.vehicles == 1
    assert summary.counts["ATTITUDE"] == flight.n
    assert summary.counts["GLOBAL_POSITION_INT"] == len(flight.gps_index)
    assert "HEARTBEAT (not an autopilot)" in summary.ignored  # the GCS is not a vehicle
    rrd = read_rrd(out)
    assert not any("vehicle_1" in p for p in rrd)

    t, xyz = transform(rrd, 0, "translation")
    np.testing.assert_allclose(t, flight.t, atol=1e-9)  # timeline: s since the first frame
    np.testing.assert_array_equal(xyz, flight.position.astype(f32))
    t, xyzw = transform(rrd, 0, "quaternion")
    np.testing.assert_allclose(t, flight.t, atol=1e-9)
    q = euler_to_quaternion(flight.euler.astype(f32).astype(float))  # ATTITUDE carries float32 Euler angles
    np.testing.assert_allclose(xyzw, q[:, [1, 2, 3, 0]], atol=1e-7)
    np.testing.assert_allclose(xyzw, flight.q[:, [1, 2, 3, 0]], atol=1e-6)
    check_trail(rrd, 0, flight.t, flight.position)
    _, euler = scalars(rrd, 0, "attitude")
    np.testing.assert_allclose(euler, np.degrees(flight.euler.astype(f32).astype(float)), rtol=1e-15)
    _, rates = scalars(rrd, 0, "body_rate", "estimate")
    np.testing.assert_allclose(rates, np.degrees(flight.rates.astype(f32).astype(float)), rtol=1e-15)
    _, pos = scalars(rrd, 0, "position", "estimate")
    np.testing.assert_array_equal(pos, flight.position.astype(f32))
    _, vel = scalars(rrd, 0, "velocity", "estimate")
    np.testing.assert_array_equal(vel, flight.velocity.astype(f32))
    t, servo = scalars(rrd, 0, "actuators", "outputs")
    np.testing.assert_allclose(t, flight.t, atol=1e-9)
    np.testing.assert_array_equal(servo, flight.outputs)  # 4 channels: unused 5…16 dropped

    g = flight.gps_index
    t, lla = scalars(rrd, 0, "global")
    np.testing.assert_allclose(t, flight.t[g], atol=1e-9)
    lla_written = np.stack([flight.lat[g], flight.lon[g], flight.alt[g]], -1)
    assert_lla_close(lla, lla_written)
    _, rel = scalars(rrd, 0, "altitude", "global")
    np.testing.assert_allclose(rel[:, 0], -flight.position[g, 2], atol=0.6e-3, rtol=0)
    _, gvel = scalars(rrd, 0, "velocity", "global")
    np.testing.assert_allclose(gvel, flight.velocity[g], atol=0.6e-2, rtol=0)  # cm/s

    log = events(rrd)
    t_arm = flight.t[flight.arm_index]
    assert log[0][:2] == (0.0, "disarmed")
    assert (0.0, "mode POSCTL", "INFO") in log
    assert (pytest.approx(t_arm), "armed", "INFO") in log
    assert (pytest.approx(t_arm), "Armed by external command", "INFO") in log


def test_tlog_vehicles_by_system_id_and_mavlink1_frames(tmp_path):
    src, out = tmp_path / "fleet.tlog", tmp_path / "fleet.rrd"
    flight = write_tlog(src, systems=(2, 1), mavlink1=True)
    summary = import_log(src, out, progress=False)
    assert summary.vehicles == 2
    rrd = read_rrd(out)
    for i in (0, 1):  # system 1 → vehicle_0, system 2 → vehicle_1 (10 m east)
        _, xyz = transform(rrd, i, "translation")
        np.testing.assert_array_equal(xyz, (flight.position + np.array([0, 10 * i, 0])).astype(f32))
        assert (pytest.approx(flight.t[flight.arm_index]), "armed", "INFO") in events(rrd, i)
        names = static(rrd, plot_path(i, "attitude"), "SeriesLines:names")
        assert names == [f"vehicle_{i} roll °", f"vehicle_{i} pitch °", f"vehicle_{i} yaw °"]  # a fleet's legend


def test_tlog_gps_about_the_origin_and_position_from_global(tmp_path):
    """GPS_RAW_INT fixes become NED about GPS_GLOBAL_ORIGIN; without LOCAL_POSITION_NED the
    vehicle still moves, by GLOBAL_POSITION_INT about the same origin."""
    from logfiles import HOME
    from pymavlink.dialects.v20 import common as mavlink

    src, out = tmp_path / "global.tlog", tmp_path / "global.rrd"
    flight = Flight()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    with open(src, "wb") as f:

        def put(t_s: float, msg) -> None:
            f.write(struct.pack(">Q", 1_000_000 + round(t_s * 1e6)) + msg.pack(mav))

        home = (round(HOME.latitude_deg * 1e7), round(HOME.longitude_deg * 1e7), round(HOME.altitude_m * 1000))
        for i in flight.gps_index:
            lat, lon, alt = round(flight.lat[i] * 1e7), round(flight.lon[i] * 1e7), round(flight.alt[i] * 1000)
            put(flight.t[i], mavlink.MAVLink_global_position_int_message(0, lat, lon, alt, 0, 0, 0, 0, 0))
            put(flight.t[i], mavlink.MAVLink_gps_raw_int_message(0, 3, lat, lon, alt, 80, 120, 0, 0, 11))
            if i == flight.gps_index[3]:  # the origin arrives late: still used for every fix
                put(flight.t[i], mavlink.MAVLink_gps_global_origin_message(*home))
    summary = import_log(src, out, progress=False)
    assert summary.counts["GPS_GLOBAL_ORIGIN"] == 1
    rrd = read_rrd(out)
    expect = flight.position[flight.gps_index]
    _, xyz = transform(rrd, 0, "translation")
    np.testing.assert_allclose(xyz, expect, atol=0.01)
    _, ned = scalars(rrd, 0, "position", "gps")
    np.testing.assert_allclose(ned, expect, atol=0.01)
    _, status = scalars(rrd, 0, "gps", "status")
    np.testing.assert_array_equal(status, [[3, 11]] * len(expect))
    check_trail(rrd, 0, flight.t[flight.gps_index], xyz)


def test_a_plain_blueprint_when_the_project_one_cannot_load(monkeypatch):
    monkeypatch.setitem(sys.modules, "sitl.viz.blueprint", None)
    assert importers.default_blueprint() is not None


def test_the_recording_uses_the_project_blueprint_and_names():
    blueprint = pytest.importorskip("sitl.viz.blueprint")
    recorder = pytest.importorskip("sitl.viz.recorder")
    assert importers.TIMELINE == recorder.TIMELINE
    origins = {origin for _, panels in blueprint.PANELS for _, origin in panels}
    ours = {f"/plots/{q}" for q in ("attitude", "body_rate", "accel", "position", "velocity", "altitude", "actuators")}
    assert ours <= origins
    assert importers.default_blueprint() is not None


# ------------------------------------------------------------------------------------- progress


@pytest.mark.parametrize("writer", [write_tlog, write_ulog])
def test_progress_follows_bytes_read(tmp_path, writer):
    src = tmp_path / "big.log"
    writer(src, Flight(n=2500))
    size = src.stat().st_size
    seen: list[tuple[int, int]] = []
    import_log(src, tmp_path / "big.rrd", progress=lambda done, total: seen.append((done, total)))
    assert len(seen) >= 5
    assert all(total == size for _, total in seen)
    done = [d for d, _ in seen]
    assert done == sorted(done) and len(set(done)) == len(done)
    assert done[-1] == size


def test_progress_is_silent_when_stderr_is_not_a_terminal(tmp_path, capsys):
    src = tmp_path / "f.tlog"
    write_tlog(src)
    import_log(src, tmp_path / "f.rrd", progress=True)
    captured = capsys.readouterr()
    assert captured.err == "" and captured.out == ""


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


@pytest.mark.parametrize("with_tqdm", [True, False])
def test_progress_on_a_terminal(monkeypatch, with_tqdm):
    if with_tqdm:
        pytest.importorskip("tqdm")
    else:
        monkeypatch.setitem(sys.modules, "tqdm", None)  # import tqdm → ImportError
    term = _Terminal()
    bar = importers._Progress(10_000_000, "import x", True, stream=term)
    for done in range(0, 10_000_001, 100_000):
        bar.update(done)
    bar.close()
    text = term.getvalue()
    assert "import x" in text
    if not with_tqdm:  # the plain line: rewritten in place, at most a few times a second
        assert "100.0%" in text and text.count("\r") <= 3 and text.endswith("\n")


# ------------------------------------------------------------------------------------- damage


def _assert_clean_failure(tmp_path, src, *reason):
    out = tmp_path / "out.rrd"
    with pytest.raises(LogImportError) as info:
        import_log(src, out, progress=False)
    message = str(info.value)
    assert message.startswith(str(src)) and "\n" not in message
    for word in reason:
        assert word in message
    assert not out.exists() and not (tmp_path / "out.rrd.partial").exists()
    return info.value


def test_a_file_that_is_no_log(tmp_path):
    src = tmp_path / "notes.txt"
    src.write_text("this is not a flight log, just some text that is long enough\n" * 3)
    _assert_clean_failure(tmp_path, src, "not a ULog or MAVLink tlog")
    (tmp_path / "empty.ulg").write_bytes(b"")
    _assert_clean_failure(tmp_path, tmp_path / "empty.ulg", "not a ULog or MAVLink tlog")
    _assert_clean_failure(tmp_path, tmp_path / "missing.tlog", "cannot read")
    lookalike = tmp_path / "lookalike.bin"  # a MAVLink 2 start byte where a tlog has one, then junk
    lookalike.write_bytes(bytes(8) + b"\xfd\x09" + bytes(range(40)))
    _assert_clean_failure(tmp_path, lookalike, "not a ULog or MAVLink tlog")


def test_truncated_and_corrupt_ulog(tmp_path):
    good = tmp_path / "good.ulg"
    write_ulog(good)
    data = good.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:-5])
    _assert_clean_failure(tmp_path, cut, "truncated ULog")
    (tmp_path / "head.ulg").write_bytes(data[:10])
    _assert_clean_failure(tmp_path, tmp_path / "head.ulg", "truncated ULog", "header")
    bad = tmp_path / "bad.ulg"
    middle = len(data) // 2
    bad.write_bytes(data[:middle] + bytes(40) + data[middle + 40 :])
    _assert_clean_failure(tmp_path, bad, "corrupt ULog")

    summary = import_log(cut, tmp_path / "cut.rrd", progress=False, allow_damaged=True)
    assert any("truncated" in w for w in summary.warnings)
    assert summary.counts["vehicle_attitude"] >= 99


def test_truncated_and_corrupt_tlog(tmp_path):
    good = tmp_path / "good.tlog"
    flight = write_tlog(good)
    data = good.read_bytes()
    cut = tmp_path / "cut.tlog"
    cut.write_bytes(data[:-7])
    _assert_clean_failure(tmp_path, cut, "truncated tlog")
    bad = tmp_path / "bad.tlog"
    middle = len(data) // 2
    bad.write_bytes(data[:middle] + bytes(30) + data[middle + 30 :])
    _assert_clean_failure(tmp_path, bad, "corrupt tlog", "at byte")

    whole = sum(import_log(good, tmp_path / "good.rrd", progress=False).counts.values())
    summary = import_log(bad, tmp_path / "bad.rrd", progress=False, allow_damaged=True)
    assert len(summary.warnings) == 1 and "corrupt tlog" in summary.warnings[0]
    assert whole - 3 <= sum(summary.counts.values()) < whole  # only the damaged frames are lost
    assert summary.counts["ATTITUDE"] >= flight.n - 1


def test_a_log_with_nothing_we_import(tmp_path):
    src = tmp_path / "cpu.ulg"
    with open(src, "wb") as f:
        w = ULogWriter(f, start_us=0)
        w.format("cpuload", [("uint64_t", "timestamp", 0), ("float", "load", 0)])
        w.subscribe("cpuload")
        w.data("cpuload", {"timestamp": 5, "load": 0.5})
    _assert_clean_failure(tmp_path, src, "nothing to import")


# ------------------------------------------------------------------------------------- command line


def test_main_import(tmp_path, capsys):
    src = tmp_path / "flight.tlog"
    write_tlog(src)
    assert main_import([str(src), "--no-progress"]) == 0
    assert (tmp_path / "flight.rrd").exists()  # default: FILE with .rrd
    assert "ATTITUDE" in capsys.readouterr().out
    assert main_import([str(src), "-o", str(tmp_path / "x.rrd")]) == 0
    capsys.readouterr()

    junk = tmp_path / "junk.tlog"
    junk.write_bytes(bytes(range(256)) * 4)
    assert main_import([str(junk), "-o", str(tmp_path / "j.rrd")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("sitl import-log: error: ") and "Traceback" not in err


@pytest.mark.skipif(shutil.which("rerun") is None, reason="no rerun CLI")
def test_recordings_verify(tmp_path):
    for writer, name in ((write_ulog, "f.ulg"), (write_tlog, "f.tlog")):
        writer(tmp_path / name)
        out = tmp_path / (name + ".rrd")
        import_log(tmp_path / name, out, progress=False)
        result = subprocess.run(["rerun", "rrd", "verify", str(out)], capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr
