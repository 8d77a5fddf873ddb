"""DBC codec: fast path against cantools, CRC-8 against its published check value, bus load."""
import random

import cantools
import numpy as np
import pytest

from rig.codec import RigCodec, UNIT_TO_SI, crc8_sae_j1850, frame_bits_worst_case
from rig.errors import RigInputError
from tests.conftest import CONFIG


@pytest.fixture(scope="module")
def codec():
    return RigCodec(CONFIG / "closed_centre_ehps.dbc")


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(CONFIG / "closed_centre_ehps.dbc"))


def test_crc8_sae_j1850_check_value():
    # CRC catalogue: CRC-8/SAE-J1850, check("123456789") = 0x4B
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc8_sae_j1850(b"") == 0x00


def test_fast_path_matches_cantools_both_ways(codec, db):
    rng = random.Random(7)
    for f in codec.frames:
        msg = db.get_message_by_frame_id(f.frame_id)
        for trial in range(200):
            si = {}
            phys = {}
            for key, name, unit, factor, lo, hi in f.signal_info():
                sig = msg.get_signal_by_name(name)
                raw = rng.randint(int(round((sig.minimum - sig.offset) / sig.scale)),
                                  int(round((sig.maximum - sig.offset) / sig.scale)))
                phys[name] = raw * sig.scale + sig.offset
                si[key] = phys[name] * factor
            counter = trial & 0xF
            data = f.encode(si, counter)
            # cantools decodes what we encoded
            decoded = db.decode_message(f.frame_id, data, decode_choices=False)
            for name, v in phys.items():
                assert decoded[name] == pytest.approx(v, abs=1e-9), (f.name, name)
            assert decoded["alive_counter"] == counter
            assert decoded["crc8"] == crc8_sae_j1850(f.frame_id.to_bytes(2, "little") + data[:-1])
            # we decode what cantools encoded
            ref = db.encode_message(f.frame_id, {**phys, "alive_counter": counter,
                                                 "crc8": decoded["crc8"]})
            assert ref == data
            values, ctr, crc_ok, bad = f.decode(ref)
            assert crc_ok and ctr == counter and bad == ()
            for key, name, unit, factor, lo, hi in f.signal_info():
                assert values[key] == pytest.approx(phys[name] * factor, rel=1e-12, abs=1e-15)


def test_si_units_at_the_edge(codec):
    f = codec.by_name["SENSOR_PRESSURE"]
    data = f.encode({"supply_pressure_pa": 200e5, "right_chamber_pressure_pa": 55.5e5,
                     "left_chamber_pressure_pa": 0.0}, 0)
    values, *_ = f.decode(data)
    assert values["right_chamber_pressure_pa"] == pytest.approx(55.5e5)
    assert UNIT_TO_SI["bar"][1] == 1e5


def test_encode_saturates_instead_of_wrapping(codec):
    f = codec.by_name["SENSOR_STEERING"]
    data = f.encode({"torsion_bar_torque_nm": 1e6, "steering_wheel_angle_rad": -1e6,
                     "rack_position_m": 0.0}, 0)
    values, _, crc_ok, bad = f.decode(data)
    assert crc_ok
    assert values["torsion_bar_torque_nm"] == pytest.approx(32.767)
    assert values["steering_wheel_angle_rad"] < 0
    assert set(bad) == {"torsion_bar_torque_nm", "steering_wheel_angle_rad"}


def test_corrupted_byte_fails_crc(codec):
    f = codec.by_name["SENSOR_STEERING"]
    data = bytearray(f.encode({"torsion_bar_torque_nm": 1.0, "steering_wheel_angle_rad": 0.1,
                               "rack_position_m": 0.001}, 3))
    for i in range(len(data)):
        for bit in range(8):
            bad = bytearray(data)
            bad[i] ^= 1 << bit
            assert f.decode(bytes(bad))[2] is False


def stuffed_length(bits):
    """Bits after CAN's bit stuffing: after five equal bits a complement is inserted, and
    it counts towards the next run (ISO 11898-1)."""
    out, run, last = 0, 0, None
    for b in bits:
        out += 1
        run = run + 1 if b == last else 1
        last = b
        if run == 5:
            out += 1
            last, run = 1 - b, 1
    return out


@pytest.mark.parametrize("n", range(9))
def test_frame_bits_are_the_fields_and_the_worst_stuffing(n):
    """Classic 11-bit frame, field by field: SOF 1, id 11, RTR 1, IDE 1, r0 1, DLC 4, data
    8n, CRC 15 (the stuffed part: 34 + 8n bits), CRC delimiter 1, ACK 2, EOF 7, interframe
    space 3. The worst stuffing is the stuffed part made of runs that each trip a stuff bit
    as early as possible: a run of five, then runs of four (each stuff bit begins the next
    run); no bit pattern stuffs more (random patterns, counted here)."""
    stuffable = 1 + 11 + 1 + 1 + 1 + 4 + 8 * n + 15
    fixed = 1 + 2 + 7 + 3
    worst = [0] * 5
    while len(worst) < stuffable:
        worst += [1 - worst[-1]] * 4
    worst = worst[:stuffable]
    assert frame_bits_worst_case(n) == stuffed_length(worst) + fixed
    rng = np.random.default_rng(n)
    for _ in range(300):
        bits = rng.integers(0, 2, stuffable)
        bits[:rng.integers(0, stuffable)] = 0                 # long runs too
        assert stuffed_length(bits) + fixed <= frame_bits_worst_case(n)
    if n == 8:
        assert frame_bits_worst_case(8) == 135                # the textbook figure


def test_bus_load_from_the_dbc(codec):
    load, rows = codec.bus_load(1000.0, 1_000_000)
    expected = (1000 * (3 * 0 + 135 + 135 + frame_bits_worst_case(4))      # three sensor frames
                + 1000 * frame_bits_worst_case(3)                          # the bench's safety
                + 1000 * (135 + frame_bits_worst_case(4))                  # two command frames
                + 10 * 135) / 1e6                                          # status at 10 Hz
    assert load == pytest.approx(expected)
    assert {r[0] for r in rows} == {f.name for f in codec.frames}


def test_dbc_without_crc_is_refused(tmp_path):
    text = (CONFIG / "closed_centre_ehps.dbc").read_text().replace(
        ' SG_ crc8 : 24|8@1+ (1,0) [0|255] "" RIG\n', "", 1)
    p = tmp_path / "nocrc.dbc"
    p.write_text(text)
    with pytest.raises(RigInputError, match="SENSOR_LOAD has no crc8"):
        RigCodec(p)


@pytest.mark.parametrize("n", [4, 8, 16])
def test_rig_frames_are_the_messages_python_can_builds(n):
    """data_frame builds its frames slot by slot: the same as can.Message's constructor."""
    import can
    from rig.canio import data_frame
    data = bytes(range(n))
    fast = data_frame(0x123, data, 1.5)
    ref = can.Message(arbitration_id=0x123, data=data, is_extended_id=False, timestamp=1.5,
                      is_fd=n > 8, bitrate_switch=n > 8)
    for slot in can.Message.__slots__:
        if slot != "__weakref__":
            assert getattr(fast, slot) == getattr(ref, slot), slot
    assert fast.equals(ref) and isinstance(fast, can.Message)
