"""Property-based fuzzing of the frame decoders, the config loader, the script loader and recordings:
no crash (only the documented error types, one line naming what is wrong) and no garbage accepted."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motionbridge.config import ConfigError, load_config
from motionbridge.io.messages import Codec, FrameChecker, Sensors, ValveCommand, ValveMode
from motionbridge.monitors import MonitorParams

CODEC = Codec()
MS = CODEC.message_set
IDS = [MS[n].frame_id for n in ("ValveCommand", "EStop", "BridgeHeartbeat", "Sensors", "NodeHeartbeat")]
FAST = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@FAST
@given(fid=st.one_of(st.sampled_from(IDS), st.integers(0, 0x7FF)), data=st.binary(min_size=0, max_size=64),
       fd=st.booleans(), ext=st.booleans(), err=st.booleans())
def test_frame_checker_never_crashes_and_counts_every_drop(fid, data, fd, ext, err):
    fc = FrameChecker(CODEC, ("ValveCommand", "EStop", "BridgeHeartbeat"))
    acc = fc.check(fid, data, 0.0, is_fd=fd, is_extended=ext, is_error=err)
    if acc is None:
        assert fc.drops.dropped == 1
    else:  # accepted: a well-formed frame of an accepted id whose checksum holds and values are in range
        assert fc.drops.dropped == 0 and fid in IDS[:3] and not (ext or err)
        if isinstance(acc.message, ValveCommand):
            u = acc.message.u
            assert u.shape == (7,) and np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)


@FAST
@given(u=st.lists(st.floats(-1, 1, allow_nan=False), min_size=7, max_size=7), counter=st.integers(0, 255),
       flip=st.integers(0, 10_000))
def test_a_corrupted_valid_frame_is_dropped(u, counter, flip):
    fid, data = CODEC.encode(ValveCommand(np.array(u), ValveMode.ENABLE), counter)
    bad = bytearray(data)
    bit = flip % (8 * len(bad))
    bad[bit // 8] ^= 1 << (bit % 8)  # any single bit flipped: the CRC must catch it
    fc = FrameChecker(CODEC, ("ValveCommand",))
    assert fc.check(fid, bytes(data), 0.0) is not None
    fc2 = FrameChecker(CODEC, ("ValveCommand",))
    assert fc2.check(fid, bytes(bad), 0.0) is None and fc2.drops.dropped == 1


def test_repeated_and_stale_counters_are_dropped():
    fid, d5 = CODEC.encode(ValveCommand(np.zeros(7), ValveMode.ENABLE), 5)
    _, d4 = CODEC.encode(ValveCommand(np.zeros(7), ValveMode.ENABLE), 4)
    fc = FrameChecker(CODEC, ("ValveCommand",))
    assert fc.check(fid, d5, 0.0) is not None
    assert fc.check(fid, d5, 0.001) is None  # repeated
    assert fc.check(fid, d4, 0.002) is None  # stale
    assert fc.drops.dropped == 2


@FAST
@given(u=st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-5, 5)), min_size=7, max_size=7))
def test_out_of_range_commands_are_rejected_at_encode(u):
    u = np.array(u)
    ok = np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0)
    if ok:
        CODEC.encode(ValveCommand(u, ValveMode.ENABLE), 0)
    else:
        with pytest.raises(ValueError):
            CODEC.encode(ValveCommand(u, ValveMode.ENABLE), 0)


toml_values = st.one_of(st.integers(-10**9, 10**9), st.floats(allow_nan=False), st.text(max_size=8), st.booleans(),
                        st.lists(st.integers(), max_size=3))


@FAST
@given(key=st.sampled_from(sorted(MonitorParams.__dataclass_fields__)), value=toml_values)
def test_config_loader_fuzz_monitors_table(tmp_path_factory, key, value):
    import tomllib

    from motionbridge.config import from_table, section

    p = tmp_path_factory.mktemp("cfg") / "c.toml"
    lit = repr(value).replace("True", "true").replace("False", "false") if not isinstance(value, str) else \
        '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    p.write_text(f"[monitors]\n{key} = {lit}\n", encoding="utf-8")
    try:
        tomllib.loads(p.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError:
        with pytest.raises(ConfigError):
            load_config(p)
        return
    cfg = load_config(p)
    try:
        params = from_table(MonitorParams, section(cfg, "monitors"), "monitors")
    except ConfigError as exc:
        assert key in str(exc) and "\n" not in str(exc)
        return
    got = getattr(params, key)
    assert got == pytest.approx(float(value))  # accepted: it was a number in range


@FAST
@given(text=st.text(max_size=300))
def test_config_loader_fuzz_text(tmp_path_factory, text):
    p = tmp_path_factory.mktemp("cfgt") / "c.toml"
    p.write_text(text, encoding="utf-8")
    try:
        load_config(p)
    except ConfigError as exc:
        assert str(exc)


@FAST
@given(text=st.text(alphabet=st.sampled_from(list("t_s,pitchrolthrelfapg0123456789.-e\n# nan")), max_size=200))
def test_script_loader_fuzz(tmp_path_factory, text):
    from motionbridge.flightmodel.pilot_input import PilotCommand, ScriptedInput
    from motionbridge.flightmodel.errors import FlightModelError  # noqa: F401 (the package's error family)

    p = tmp_path_factory.mktemp("scr") / "s.csv"
    p.write_text(text, encoding="utf-8")
    try:
        s = ScriptedInput.from_csv(p, PilotCommand())
    except ValueError as exc:
        assert str(exc) and "\n" not in str(exc)
        return
    # accepted: finite, increasing times and values in range
    assert np.all(np.isfinite(s.t_s)) and np.all(np.diff(s.t_s) > 0)
    c = s.read(float(s.t_s[0]))
    assert -1.0 <= c.pitch <= 1.0 and -1.0 <= c.roll <= 1.0 and 0.0 <= c.throttle <= 1.0


def test_truncated_script_is_rejected_with_the_row(tmp_path):
    from motionbridge.flightmodel.pilot_input import PilotCommand, ScriptedInput

    p = tmp_path / "cut.csv"
    p.write_text("t_s,pitch\n0,0\n1,0.5\n2,", encoding="utf-8")
    with pytest.raises(ValueError, match="row 4"):
        ScriptedInput.from_csv(p, PilotCommand())


@settings(max_examples=25, deadline=None)
@given(cut=st.floats(0.05, 0.95))
def test_truncated_recording_part_is_reported_not_crashing(tmp_path_factory, cut):
    from motionbridge.io.recording import Recorder, read_telemetry

    d = tmp_path_factory.mktemp("rec") / "run"
    rec = Recorder(d, {"test": True}, part_ticks=10)
    for k in range(30):
        rec.row({"t_s": k * 1e-3, "x": np.array([k, 2.0 * k])})
    rec.close()
    parts = sorted((d / "telemetry").glob("part-*.parquet"))
    assert len(parts) == 3
    raw = parts[-1].read_bytes()
    parts[-1].write_bytes(raw[: int(len(raw) * cut)])
    tel = read_telemetry(d)
    assert tel.n == 20 and len(tel.unreadable_parts) == 1
