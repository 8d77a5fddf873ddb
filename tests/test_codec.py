"""DBC codec: fast path against cantools, CRC-8 against its published check value, bus load."""
import random

import cantools
import numpy as np
import pytest

from rig.canbus.codec import UNIT_TO_SI, RigCodec, crc8_sae_j1850, frame_bits_worst_case
from rig.errors import RigInputError
from tests.conftest import CONFIG, built_once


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


ALL_DBCS = sorted(CONFIG.parent.glob("*/*.dbc"))


@pytest.mark.parametrize("path", ALL_DBCS, ids=lambda p: p.name)
def test_fast_path_matches_cantools_both_ways(path):
    """Every frame of every article's DBC (whole-byte signals packed by struct, the others
    by shifts): what we encode cantools decodes, what cantools encodes we decode."""
    codec, db = RigCodec(path), cantools.database.load_file(str(path))
    rng = random.Random(7)
    for f in codec.frames:
        msg = db.get_message_by_frame_id(f.frame_id)
        for trial in range(200):
            si = {}
            phys = {}
            for key, name, _unit, factor, _lo, _hi in f.signal_info():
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
            for key, name, _unit, factor, _lo, _hi in f.signal_info():
                assert values[key] == pytest.approx(phys[name] * factor, rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("path", ALL_DBCS, ids=lambda p: p.name)
def test_any_bytes_decode_as_cantools_reads_them(path):
    """Random bytes, the bits no signal uses set too: each signal's raw value, the counter
    and the CRC verdict as cantools and the CRC's definition give them."""
    codec, db = RigCodec(path), cantools.database.load_file(str(path))
    rng = random.Random(11)
    for f in codec.frames:
        for _ in range(300):
            data = bytes(rng.randrange(256) for _ in range(f.length))
            if rng.random() < 0.5:      # half of them with their right CRC
                data = data[:-1] + bytes((crc8_sae_j1850(f.frame_id.to_bytes(2, "little")
                                                        + data[:-1]),))
            ref = db.decode_message(f.frame_id, data, decode_choices=False, scaling=False)
            values, ctr, crc_ok, _bad = f.decode(data)
            assert ctr == ref["alive_counter"]
            assert crc_ok == (ref["crc8"] == crc8_sae_j1850(f.frame_id.to_bytes(2, "little")
                                                            + data[:-1]))
            for key, name, _unit, factor, _lo, _hi in f.signal_info():
                sig = db.get_message_by_frame_id(f.frame_id).get_signal_by_name(name)
                # the same float operations as the codec's, on cantools' raw integer
                expected = ref[name] * (sig.scale * factor)
                if sig.offset:
                    expected += sig.offset * factor
                assert values[key] == expected, (f.name, name)


def test_whole_byte_frames_pack_in_one_struct_call_and_the_rest_by_shifts(codec):
    """Both generated paths are in use on the closed-centre bus (so the tests above check
    both): the sensor frames' signals fill whole bytes, the assist command's are 12 bits."""
    by_name = codec.by_name
    for name in ("SENSOR_STEERING", "SENSOR_PRESSURE", "SENSOR_LOAD"):
        assert "unpack_from(b)" in by_name[name].source and "pack(" in by_name[name].source
    for name in ("COMMAND_ASSIST", "BENCH_SAFETY", "RIG_STATUS"):
        assert "int.from_bytes" in by_name[name].source and "unpack" not in by_name[name].source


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

    from rig.canbus.canio import data_frame
    data = bytes(range(n))
    fast = data_frame(0x123, data, 1.5)
    ref = can.Message(arbitration_id=0x123, data=data, is_extended_id=False, timestamp=1.5,
                      is_fd=n > 8, bitrate_switch=n > 8)
    for slot in can.Message.__slots__:
        if slot != "__weakref__":
            assert getattr(fast, slot) == getattr(ref, slot), slot
    assert fast.equals(ref) and isinstance(fast, can.Message)


# --- the DBC's rules at their boundaries: the shipped file with one edit, loaded directly ---
DBC_TEXT = (CONFIG / "closed_centre_ehps.dbc").read_text()


def load_edited(tmp_path, old, new):
    assert DBC_TEXT.count(old) == 1, old
    p = tmp_path / "edited.dbc"
    p.write_text(DBC_TEXT.replace(old, new))
    return RigCodec(p)


def refused_with(tmp_path, old, new, needle):
    with pytest.raises(RigInputError) as info:
        load_edited(tmp_path, old, new)
    assert needle in str(info.value), str(info.value)


def test_a_frame_without_a_cycle_time_is_refused_at_a_cycle_time_of_0(tmp_path):
    """Every rig frame is periodic, and bus tools read its period from GenMsgCycleTime: 0
    (the definition's default, which cantools reads as none) is refused, 1 ms is read."""
    refused_with(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 1280 100;',
                 'BA_ "GenMsgCycleTime" BO_ 1280 0;', "RIG_STATUS has no GenMsgCycleTime")
    assert load_edited(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 1280 100;',
                       'BA_ "GenMsgCycleTime" BO_ 1280 1;').frame("RIG_STATUS").cycle_time_s \
        == 0.001
    # an every-cycle frame needs one too (RigEveryCycle says whose period it is, not how long)
    refused_with(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 274 1;\n', "",
                 "SENSOR_LOAD has no GenMsgCycleTime")


def test_the_alive_counter_must_end_at_the_crc_byte_at_the_latest(tmp_path):
    """SENSOR_STEERING: 8 bytes, CRC at bit 56; the counter's 4 bits may start at 52, not
    53 (cantools' strict load refuses that overlap before the codec's own check can)."""
    ok = load_edited(tmp_path, ' SG_ alive_counter : 48|4@1+ (1,0) [0|15] "" RIG\n SG_ crc8 : '
                               '56|8@1+ (1,0) [0|255] "" RIG\n\nBO_ 273',
                     ' SG_ alive_counter : 52|4@1+ (1,0) [0|15] "" RIG\n SG_ crc8 : '
                     '56|8@1+ (1,0) [0|255] "" RIG\n\nBO_ 273')
    assert ok.frame("SENSOR_STEERING").counter_shift == 52
    refused_with(tmp_path, ' SG_ alive_counter : 48|4@1+ (1,0) [0|15] "" RIG\n SG_ crc8 : '
                           '56|8@1+ (1,0) [0|255] "" RIG\n\nBO_ 273',
                 ' SG_ alive_counter : 53|4@1+ (1,0) [0|15] "" RIG\n SG_ crc8 : '
                 '56|8@1+ (1,0) [0|255] "" RIG\n\nBO_ 273', "alive_counter")
    refused_with(tmp_path, ' SG_ alive_counter : 48|4@1+ (1,0) [0|15] "" RIG\n SG_ crc8 : '
                           '56|8@1+ (1,0) [0|255] "" RIG\n\nBO_ 273',
                 ' SG_ alive_counter : 48|3@1+ (1,0) [0|7] "" RIG\n SG_ crc8 : '
                 '56|8@1+ (1,0) [0|255] "" RIG\n\nBO_ 273', "4 bits before the CRC byte")


@pytest.mark.parametrize("scale,range_,needle", [
    ("-0.005", "[-100|100]", "scale must be positive"),
    ("0.005", "[50|50]", "is empty"),
    ("0.005", "[0|164]", "cannot be held by 16 bits"),     # 16 signed bits hold 163.835
    ("0.005", "[-164|0]", "cannot be held by 16 bits"),    # and -163.84
])
def test_signal_scales_and_ranges_are_refused_at_their_limits(tmp_path, scale, range_, needle):
    refused_with(tmp_path, ' SG_ load_valve : 0|16@1- (0.005,0) [-100|100] "%" PLANT',
                 f' SG_ load_valve : 0|16@1- ({scale},0) {range_} "%" PLANT', needle)


def test_a_range_the_bits_just_hold_is_accepted(tmp_path):
    c = load_edited(tmp_path, ' SG_ load_valve : 0|16@1- (0.005,0) [-100|100] "%" PLANT',
                    ' SG_ load_valve : 0|16@1- (0.005,0) [-163.84|163.835] "%" PLANT')
    (key, _, _, _, lo, hi), = c.frame("COMMAND_LOAD").signal_info()
    assert key == "load_valve_frac"
    assert (lo, hi) == (pytest.approx(-1.6384, rel=1e-12), pytest.approx(1.63835, rel=1e-12))


def test_two_signals_that_map_to_one_si_name_are_refused(tmp_path):
    # "torque" in Nm is torque_nm in SI, the name a unitless signal torque_nm already has
    refused_with(tmp_path, ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG',
                 ' SG_ torque : 0|8@1- (1,0) [-100|100] "Nm" RIG\n'
                 ' SG_ torque_nm : 8|8@1- (1,0) [-100|100] "" RIG', "map to the same name")


def test_an_offset_in_a_non_si_unit_is_converted_with_the_scale(tmp_path, db):
    """bar with an offset: SI = (raw * scale + offset) * 1e5, against cantools' physical
    value times the unit's factor."""
    c = load_edited(tmp_path, ' SG_ supply_pressure : 0|16@1+ (0.005,0) [0|320] "bar" RIG',
                    ' SG_ supply_pressure : 0|16@1+ (0.005,-10) [-10|310] "bar" RIG')
    f = c.frame("SENSOR_PRESSURE")
    ref = cantools.database.load_string(c.text, database_format="dbc")
    for supply_bar in (-10.0, -2.5, 0.0, 123.455, 310.0):
        data = ref.encode_message(f.frame_id, {"supply_pressure": supply_bar,
                                               "right_chamber_pressure": 1.0,
                                               "left_chamber_pressure": 2.0,
                                               "alive_counter": 3, "crc8": 0})
        data = data[:-1] + bytes((crc8_sae_j1850(f.id_bytes + data[:-1]),))
        values, _, crc_ok, bad = f.decode(data)
        assert crc_ok and bad == ()
        assert values["supply_pressure_pa"] == pytest.approx(supply_bar * 1e5, rel=1e-12,
                                                             abs=1e-6)
        assert f.encode_values([values[k] for k in f.keys], 3) == data


def test_a_one_signal_frame_is_picked_as_a_one_element_sequence(codec):
    f = codec.frame("COMMAND_LOAD")
    assert f.keys == ("load_valve_frac",)
    pick = f.picker(["right_meter_in_valve_frac", "load_valve_frac"])
    assert pick([0.25, -0.5]) == (-0.5,)
    values, counter, crc_ok, _ = f.decode(f.encode_values(pick([0.25, -0.5]), 9))
    assert values == {"load_valve_frac": -0.5} and counter == 9 and crc_ok


def test_signal_info_gives_the_dbc_s_names_units_and_factors(codec):
    info = {key: rest for key, *rest in codec.frame("SENSOR_STEERING").signal_info()}
    assert tuple(info["steering_wheel_angle_rad"][:3]) == ("steering_wheel_angle", "deg",
                                                           UNIT_TO_SI["deg"][1])
    assert tuple(info["rack_position_m"][:3]) == ("rack_position", "mm", 1e-3)
    assert tuple(info["torsion_bar_torque_nm"][:3]) == ("torsion_bar_torque", "Nm", 1.0)


def test_the_every_cycle_frames_are_found_wherever_a_timed_frame_sits(tmp_path):
    """A DBC's frame order is arbitrary: with the status frame (10 Hz) first among the rig's
    frames, both command frames are still its every-cycle frames."""
    start = DBC_TEXT.index("BO_ 1280 RIG_STATUS")
    end = DBC_TEXT.index("\n\n", start) + 2
    status = DBC_TEXT[start:end]
    text = DBC_TEXT[:start] + DBC_TEXT[end:]
    at = text.index("BO_ 512 COMMAND_ASSIST")
    p = tmp_path / "reordered.dbc"
    p.write_text(text[:at] + status + text[at:])
    c = RigCodec(p)
    assert [f.name for f in c.sent_by("RIG")][0] == "RIG_STATUS"
    names = ["right_meter_in_valve_frac", "right_meter_out_valve_frac",
             "left_meter_in_valve_frac", "left_meter_out_valve_frac", "load_valve_frac"]
    assert [f.name for f, _ in c.pickers("RIG", names, every_cycle_only=True)] == \
        ["COMMAND_ASSIST", "COMMAND_LOAD"]


@pytest.mark.parametrize("what", ["id", "name"])
def test_a_frame_defined_twice_is_refused_naming_it(tmp_path, what):
    new = "BO_ 513 COMMAND_ASSIST: 4 RIG" if what == "name" else "BO_ 512 COMMAND_LOAD: 4 RIG"
    needle = "frame name COMMAND_ASSIST" if what == "name" else "frame id 0x200"
    refused_with(tmp_path, "BO_ 513 COMMAND_LOAD: 4 RIG", new, needle)


def test_a_dbc_that_does_not_parse_is_refused_with_the_parser_s_first_line(tmp_path):
    p = tmp_path / "broken.dbc"
    p.write_text(DBC_TEXT.replace("BO_ 513 COMMAND_LOAD: 4 RIG", "BO_ 513 COMMAND_LOAD 4 RIG"))
    with pytest.raises(RigInputError) as info:
        RigCodec(p)
    text = str(info.value)
    assert "cannot parse DBC: " in text and "\n" not in text
    try:
        cantools.database.load_string(p.read_text(), database_format="dbc", strict=True)
    except Exception as exc:                      # what the parser itself says, first line
        assert text.endswith(str(exc).splitlines()[0])
    else:
        pytest.fail("cantools parsed the broken DBC")


def test_the_transport_delay_is_classic_can_unless_fd_is_asked_for(codec):
    classic = codec.transport_delay_s(1e6, 1e-4)
    assert classic == codec.transport_delay_s(1e6, 1e-4, fd=False)
    # PLANT: 8 + 8 + 4 + 3 bytes every cycle (the bench's safety frame is sent by BENCH);
    # RIG: 8 + 4 bytes
    plant = sum(frame_bits_worst_case(n) for n in (8, 8, 4))
    rig = sum(frame_bits_worst_case(n) for n in (8, 4))
    assert classic == pytest.approx((plant + rig) / 1e6 + 1e-4, rel=1e-12)
    fd = RigCodec(CONFIG / "closed_centre_ehps_fd.dbc")        # frames over 8 bytes
    assert fd.transport_delay_s(1e6, 1e-4) == fd.transport_delay_s(1e6, 1e-4, fd=False)


def test_the_fd_lengths_are_the_standard_s_dlc_table():
    import can.util

    from rig.canbus.codec import FD_LENGTHS
    assert FD_LENGTHS == tuple(can.util.dlc2len(dlc) for dlc in range(16))


def test_the_units_convert_by_their_definitions():
    """SI per DBC unit from the units' definitions (ISO 80000), not from the table."""
    import math
    expected = {"Nm": ("nm", 1.0), "N": ("n", 1.0), "deg": ("rad", math.pi / 180.0),
                "deg/s": ("rad_s", 2 * math.pi / 360.0), "mm": ("m", 0.001),
                "bar": ("pa", 100_000.0), "%": ("frac", 1 / 100), "": ("", 1.0)}
    assert UNIT_TO_SI.keys() == expected.keys()
    for unit, (suffix, factor) in expected.items():
        assert UNIT_TO_SI[unit][0] == suffix
        assert UNIT_TO_SI[unit][1] == pytest.approx(factor, rel=1e-15), unit


def test_a_frame_signal_the_side_does_not_write_is_refused_naming_the_dbc(codec):
    with pytest.raises(RigInputError) as info:
        codec.pickers("RIG", ["right_meter_in_valve_frac"])
    assert str(info.value).startswith(str(codec.path))
    # the first of COMMAND_ASSIST's signals missing from the names, in the DBC's order
    assert "COMMAND_ASSIST: signal right_meter_out_valve_frac is not one this side of the " \
           "rig writes (it writes right_meter_in_valve_frac)" in str(info.value)


def test_a_64_bit_signal_fits_an_fd_frame(tmp_path):
    text = (CONFIG / "closed_centre_ehps_fd.dbc").read_text()
    wide = ('BO_ 600 WIDE: 16 PLANT\n SG_ wide : 0|64@1+ (1,0) [0|1000] "" RIG\n'
            ' SG_ alive_counter : 112|4@1+ (1,0) [0|15] "" RIG\n'
            ' SG_ crc8 : 120|8@1+ (1,0) [0|255] "" RIG\n\n')
    at = text.index("BO_ 512 COMMAND_ALL")
    text = text[:at] + wide + text[at:]
    text = text.replace('BA_ "RigEveryCycle" BO_ 272 1;',
                        'BA_ "RigEveryCycle" BO_ 272 1;\nBA_ "RigEveryCycle" BO_ 600 1;\n'
                        'BA_ "GenMsgCycleTime" BO_ 600 0.2;\nBA_ "VFrameFormat" BO_ 600 14;\n'
                        'BA_ "GenMsgSendType" BO_ 600 0;')
    p = tmp_path / "wide.dbc"
    p.write_text(text)
    f = RigCodec(p).frame("WIDE")
    values, counter, crc_ok, bad = f.decode(f.encode_values([1000.0], 5))
    assert values == {"wide": 1000.0} and counter == 5 and crc_ok and bad == ()


def test_a_frame_s_time_is_classic_unless_fd_is_asked_for_and_it_is_over_8_bytes():
    from rig.canbus.codec import frame_time_s
    assert frame_time_s(16, 1e6) == frame_bits_worst_case(16) / 1e6           # the default
    assert frame_time_s(4, 1e6, True, 5e6) == frame_bits_worst_case(4) / 1e6  # FD, short
    assert frame_time_s(8, 1e6, True, 5e6) == frame_bits_worst_case(8) / 1e6


def test_the_bus_load_rows_carry_each_frame_s_bits(codec):
    _, rows = codec.bus_load(1000.0, 1_000_000)
    by_name = {name: (rate, bits, load) for name, rate, bits, load in rows}
    assert by_name["COMMAND_LOAD"] == (1000.0, pytest.approx(frame_bits_worst_case(4)),
                                       pytest.approx(1000 * frame_bits_worst_case(4) / 1e6))
    assert by_name["RIG_STATUS"][:2] == (10.0, pytest.approx(frame_bits_worst_case(8)))


def test_every_frame_carries_its_period_as_bus_tools_read_it(codec):
    assert codec.frame("SENSOR_LOAD").every_cycle
    assert codec.frame("SENSOR_LOAD").cycle_time_s == 0.001          # the 1 kHz loop's
    assert not codec.frame("RIG_STATUS").every_cycle
    assert codec.frame("RIG_STATUS").cycle_time_s == 0.1


def test_the_default_pickers_include_the_timed_frames(codec):
    from rig.canbus.codec import STATUS_FIELDS
    names = ["right_meter_in_valve_frac", "right_meter_out_valve_frac",
             "left_meter_in_valve_frac", "left_meter_out_valve_frac", "load_valve_frac",
             *STATUS_FIELDS]
    assert [f.name for f, _ in codec.pickers("RIG", names)] == \
        ["COMMAND_ASSIST", "COMMAND_LOAD", "RIG_STATUS"]


def test_a_frame_of_its_counter_and_crc_alone_is_a_heartbeat(tmp_path, db):
    """SENSOR_LOAD without its force: nothing to carry but the alive counter, under its CRC
    (once, the codec's generated encoder did not compile for it)."""
    c = load_edited(tmp_path, ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG\n',
                    "")
    f = c.frame("SENSOR_LOAD")
    assert f.keys == ()
    data = f.encode_values([], 11)
    assert f.decode(data) == ({}, 11, True, ())
    ref = cantools.database.load_string(c.text, database_format="dbc")
    assert ref.decode_message(f.frame_id, data)["alive_counter"] == 11
    assert data[-1] == crc8_sae_j1850(f.id_bytes + data[:-1])


def test_a_picker_takes_a_frame_s_values_in_its_own_order(tmp_path, codec):
    """Out of a sequence ordered another way: COMMAND_ASSIST's four openings in the frame's
    key order; a heartbeat frame's picker takes nothing."""
    f = codec.frame("COMMAND_ASSIST")
    names = ["load_valve_frac"] + list(reversed(f.keys))
    values = [0.9, 0.4, 0.3, 0.2, 0.1]
    assert f.picker(names)(values) == (0.1, 0.2, 0.3, 0.4)
    beat = load_edited(tmp_path, ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] '
                                 '"N" RIG\n', "").frame("SENSOR_LOAD")
    assert beat.picker(names)(values) == ()


def test_an_alive_counter_below_the_data_is_read_around(tmp_path, db):
    """cantools lists a frame's signals by start bit: with the counter in the first four bits
    (the rules only ask it to end before the CRC byte), the force after it is still the
    frame's, and both agree with cantools."""
    c = load_edited(tmp_path, ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG\n'
                              ' SG_ alive_counter : 16|4@1+ (1,0) [0|15] "" RIG',
                    ' SG_ load_cylinder_force : 4|16@1- (1,0) [-30000|30000] "N" RIG\n'
                    ' SG_ alive_counter : 0|4@1+ (1,0) [0|15] "" RIG')
    f = c.frame("SENSOR_LOAD")
    assert f.keys == ("load_cylinder_force_n",) and f.counter_shift == 0
    data = f.encode_values([-1234.0], 6)
    assert f.decode(data) == ({"load_cylinder_force_n": -1234.0}, 6, True, ())
    ref = cantools.database.load_string(c.text, database_format="dbc").decode_message(
        f.frame_id, data)
    assert (ref["load_cylinder_force"], ref["alive_counter"]) == (-1234, 6)


def test_the_counter_and_crc_may_come_first_among_a_frame_s_signals(tmp_path):
    """A DBC's signal order is arbitrary: with the counter and CRC declared first, every
    signal after them is still the frame's."""
    block = (' SG_ torsion_bar_torque : 0|16@1- (0.001,0) [-30|30] "Nm" RIG\n'
             ' SG_ steering_wheel_angle : 16|16@1- (0.02,0) [-650|650] "deg" RIG\n'
             ' SG_ rack_position : 32|16@1- (0.0025,0) [-80|80] "mm" RIG\n'
             ' SG_ alive_counter : 48|4@1+ (1,0) [0|15] "" RIG\n'
             ' SG_ crc8 : 56|8@1+ (1,0) [0|255] "" RIG\n')
    lines = block.splitlines(keepends=True)
    c = load_edited(tmp_path, block, "".join(lines[3:] + lines[:3]))
    assert c.frame("SENSOR_STEERING").keys == ("torsion_bar_torque_nm",
                                               "steering_wheel_angle_rad", "rack_position_m")


def test_a_multiplexed_frame_is_refused(tmp_path):
    refused_with(tmp_path, ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG',
                 ' SG_ page M : 0|4@1+ (1,0) [0|15] "" RIG\n'
                 ' SG_ load_cylinder_force m0 : 4|12@1- (1,0) [-2000|2000] "N" RIG',
                 "multiplexed signals are not used")


LOAD_VALVE = ' SG_ load_valve : 0|16@1- (0.005,0) [-100|100] "%" PLANT'
SUPPLY = ' SG_ supply_pressure : 0|16@1+ (0.005,0) [0|320] "bar" RIG'


@pytest.mark.parametrize("old,new,ok", [
    # 16 signed bits at 0.005 hold [-163.84|163.835]: a range within half a step of that
    (LOAD_VALVE, ' SG_ load_valve : 0|16@1- (0.005,0) [-163.84|163.8374] "%" PLANT', True),
    (LOAD_VALVE, ' SG_ load_valve : 0|16@1- (0.005,0) [-163.84|163.8376] "%" PLANT', False),
    (LOAD_VALVE, ' SG_ load_valve : 0|16@1- (0.005,0) [-163.8424|163.835] "%" PLANT', True),
    (LOAD_VALVE, ' SG_ load_valve : 0|16@1- (0.005,0) [-163.8426|163.835] "%" PLANT', False),
    # 16 unsigned bits at 0.005 bar from -10 bar hold [-10|317.675]
    (SUPPLY, ' SG_ supply_pressure : 0|16@1+ (0.005,-10) [-10|317.675] "bar" RIG', True),
    (SUPPLY, ' SG_ supply_pressure : 0|16@1+ (0.005,-10) [-10|317.7] "bar" RIG', False),
    (SUPPLY, ' SG_ supply_pressure : 0|16@1+ (0.005,-10) [-10.002|310] "bar" RIG', True),
    (SUPPLY, ' SG_ supply_pressure : 0|16@1+ (0.005,-10) [-10.003|310] "bar" RIG', False),
])
def test_a_range_is_held_to_half_a_step_from_the_offset(tmp_path, old, new, ok):
    if ok:
        load_edited(tmp_path, old, new)
    else:
        refused_with(tmp_path, old, new, "cannot be held by 16 bits")


def test_values_at_each_signal_s_range_ends_decode_in_range(codec, db):
    for f in codec.frames:
        msg = db.get_message_by_frame_id(f.frame_id)
        for end in ("minimum", "maximum"):
            phys = {s.name: getattr(s, end) for s in msg.signals
                    if s.name not in ("alive_counter", "crc8")}
            data = db.encode_message(f.frame_id, {**phys, "alive_counter": 0, "crc8": 0})
            data = data[:-1] + bytes((crc8_sae_j1850(f.id_bytes + data[:-1]),))
            values, _, crc_ok, bad = f.decode(data)
            assert crc_ok and bad == (), (f.name, end, bad)


def test_a_dbc_that_is_not_cp1252_text_and_a_missing_frame_are_refused(tmp_path, codec):
    p = tmp_path / "binary.dbc"
    p.write_bytes(DBC_TEXT.encode("cp1252")[:40] + b"\x81" + DBC_TEXT.encode("cp1252")[40:])
    with pytest.raises(RigInputError, match="not a text DBC file: byte 40 is not cp1252"):
        RigCodec(p)
    with pytest.raises(RigInputError, match="DBC has no frame NOPE"):
        codec.frame("NOPE")


def test_a_negative_cycle_time_is_refused_as_none(tmp_path):
    refused_with(tmp_path, 'BA_ "GenMsgCycleTime" BO_ 1280 100;',
                 'BA_ "GenMsgCycleTime" BO_ 1280 -5;', "RIG_STATUS has no GenMsgCycleTime")


@pytest.mark.parametrize("scale,range_,needle", [
    ("0", "[-100|100]", "scale must be positive (got 0)"),
    ("0.005", "[100|-100]", "range [100|-100] is empty"),
])
def test_a_zero_scale_and_a_reversed_range_are_refused(tmp_path, scale, range_, needle):
    refused_with(tmp_path, LOAD_VALVE, f' SG_ load_valve : 0|16@1- ({scale},0) {range_} "%" PLANT',
                 needle)


def test_two_overlapping_signals_are_refused_by_the_strict_parser(tmp_path):
    other = ' SG_ other : 8|8@1- (1,0) [-100|100] "%" PLANT'
    refused_with(tmp_path, LOAD_VALVE, LOAD_VALVE + "\n" + other,
                 "other and load_valve are overlapping")


def test_a_range_that_ends_at_zero_is_held_in_range_at_its_end(tmp_path):
    """The in-range tolerance is relative to each end (1e-9 of it): an end at 0 is exact."""
    c = load_edited(tmp_path, LOAD_VALVE, ' SG_ load_valve : 0|16@1- (0.005,0) [-100|0] "%" PLANT')
    f = c.frame("COMMAND_LOAD")
    for value, bad in ((0.0, ()), (-1.0, ()), (0.00005, ("load_valve_frac",))):
        assert f.decode(f.encode_values([value], 0))[3] == bad, value


def test_the_lowest_of_several_twice_defined_ids_and_names_is_named(tmp_path):
    p = tmp_path / "twice.dbc"
    p.write_text(DBC_TEXT.replace("BO_ 513 COMMAND_LOAD: 4 RIG", "BO_ 512 COMMAND_LOAD: 4 RIG")
                 .replace("BO_ 274 SENSOR_LOAD: 4 PLANT", "BO_ 273 SENSOR_LOAD: 4 PLANT"))
    with pytest.raises(RigInputError, match="frame id 0x111 is defined more than once"):
        RigCodec(p)
    p.write_text(DBC_TEXT.replace("BO_ 513 COMMAND_LOAD: 4 RIG", "BO_ 513 COMMAND_ASSIST: 4 RIG")
                 .replace("BO_ 274 SENSOR_LOAD: 4 PLANT", "BO_ 274 BENCH_SAFETY: 4 PLANT"))
    with pytest.raises(RigInputError, match="frame name BENCH_SAFETY is defined more than once"):
        RigCodec(p)


def test_a_dbc_that_cannot_be_read_is_refused_with_the_system_s_reason(tmp_path, monkeypatch):
    p = tmp_path / "rig.dbc"
    p.write_text(DBC_TEXT)

    def unreadable(self):
        raise PermissionError(13, "Permission denied", str(self))
    monkeypatch.setattr(type(p), "read_bytes", unreadable)
    with pytest.raises(RigInputError, match="cannot read: Permission denied"):
        RigCodec(p)


def test_the_bus_load_is_classic_can_unless_fd_is_asked_for():
    """On the FD DBC (frames over 8 bytes, which only FD carries as such)."""
    fd_codec = RigCodec(CONFIG / "closed_centre_ehps_fd.dbc")
    assert max(f.length for f in fd_codec.frames) > 8
    classic = fd_codec.bus_load(1000.0, 1e6)
    assert classic == fd_codec.bus_load(1000.0, 1e6, fd=False)
    assert classic[0] > fd_codec.bus_load(1000.0, 1e6, fd=True, data_bitrate_bps=2e6)[0]


def test_a_counter_in_the_high_nibble_of_its_byte_packs_beside_whole_byte_signals(tmp_path):
    """The struct path with the counter in bits 4-7 of its byte (the low ones unused):
    encoded and decoded as cantools does, in both directions."""
    c = load_edited(tmp_path, ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG\n'
                              ' SG_ alive_counter : 16|4@1+ (1,0) [0|15] "" RIG',
                    ' SG_ load_cylinder_force : 0|16@1- (1,0) [-30000|30000] "N" RIG\n'
                    ' SG_ alive_counter : 20|4@1+ (1,0) [0|15] "" RIG')
    f = c.frame("SENSOR_LOAD")
    assert "unpack_from(b)" in f.source and f.counter_shift == 20
    db = cantools.database.load_string(c.text, database_format="dbc")
    for counter in range(16):
        data = f.encode_values([-1234.0], counter)
        assert data[2] == counter << 4
        ref = db.decode_message(f.frame_id, data)
        assert (ref["load_cylinder_force"], ref["alive_counter"]) == (-1234, counter)
        assert f.decode(data) == ({"load_cylinder_force_n": -1234.0}, counter, True, ())
        # the unused low bits of the counter's byte are not the counter's
        noisy = data[:2] + bytes((data[2] | 0x0F,))
        noisy += bytes((crc8_sae_j1850(f.frame_id.to_bytes(2, "little") + noisy),))
        assert f.decode(noisy)[1:3] == (counter, True)


# --- the cache of DBC descriptions (codec.describe, kept by the DBC's hash) ---

def frame_facts(codec):
    """Everything a codec's frames carry that the rig reads, and their generated code."""
    return codec.bus_type, [
        (f.name, f.frame_id, f.length, f.senders, f.every_cycle, f.cycle_time_s, f.send_type,
         f.is_fd, f.bitrate_switch, f.counter_shift, f.signals, f.start_values, f.source)
        for f in codec.frames]


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    return tmp_path / "cache" / "ehps-rig" / "dbc"


def refuse_parsing(monkeypatch):
    from rig.canbus import codec as codec_module

    def parse(path, text):
        raise AssertionError("parsed the DBC again")
    monkeypatch.setattr(codec_module, "parse", parse)


@pytest.mark.parametrize("path", ALL_DBCS, ids=lambda p: p.name)
def test_a_codec_from_the_cache_is_the_codec_from_the_dbc(path, own_cache, monkeypatch):
    parsed = RigCodec(path)
    assert len(list(own_cache.glob("*.json"))) == 1
    refuse_parsing(monkeypatch)
    kept = RigCodec(path)
    assert frame_facts(kept) == frame_facts(parsed)


def test_an_edited_dbc_is_read_again_not_taken_from_the_cache(own_cache, tmp_path):
    text = (CONFIG / "closed_centre_ehps.dbc").read_text(encoding="cp1252")
    dbc = tmp_path / "rig.dbc"
    dbc.write_text(text, encoding="cp1252")
    before = RigCodec(dbc).frame("RIG_STATUS").cycle_time_s
    dbc.write_text(text.replace('BA_ "GenMsgCycleTime" BO_ 1280 100;',
                                'BA_ "GenMsgCycleTime" BO_ 1280 200;'), encoding="cp1252")
    assert (before, RigCodec(dbc).frame("RIG_STATUS").cycle_time_s) == (0.1, 0.2)
    assert len(list(own_cache.glob("*.json"))) == 2


@pytest.mark.parametrize("garbage", ["{not json", '{"bus_type": "CAN", "frames": [{}]}',
                                     '{"frames": 3}', "[]", "", "[" * 100000])
def test_a_damaged_cache_file_is_read_past_and_written_again(garbage, own_cache):
    path = CONFIG / "closed_centre_ehps.dbc"
    good = frame_facts(RigCodec(path))
    (kept,) = own_cache.glob("*.json")
    kept.write_text(garbage, encoding="utf-8")
    assert frame_facts(RigCodec(path)) == good
    assert kept.read_text(encoding="utf-8") != garbage


def kept_file(own_cache):
    import json
    (kept,) = own_cache.glob("*.json")
    return kept, json.loads(kept.read_text(encoding="utf-8"))


def test_a_cache_file_changed_in_one_digit_is_not_taken(own_cache):
    """A flipped digit keeps the file JSON and every check's ranges: its digest tells."""
    import json
    path = CONFIG / "closed_centre_ehps.dbc"
    good = frame_facts(RigCodec(path))
    kept, content = kept_file(own_cache)
    signal = content["frames"][1]["signals"][0]
    signal["scale"] *= 4
    kept.write_text(json.dumps(content), encoding="utf-8")
    from rig.canbus.codec import kept_description
    assert kept_description(content["key"]) is None
    assert frame_facts(RigCodec(path)) == good


@pytest.mark.parametrize("field, value", [("start", "__import__('os').getpid() and 0"),
                                          ("start", 8.0), ("is_signed", 1),
                                          ("length", True), ("name", None)])
def test_a_cache_file_with_a_field_of_another_type_is_not_taken(field, value, own_cache):
    """A file whose digest was taken again after an edit (not damage: a hand) is still read
    only where every field has cantools' own type: nothing but whole numbers reaches the
    generated code's shifts, nothing but real flags its branches."""
    import json

    from rig.canbus.codec import _digest, kept_description
    path = CONFIG / "closed_centre_ehps.dbc"
    good = frame_facts(RigCodec(path))
    kept, content = kept_file(own_cache)
    assert kept_description(content["key"]) is not None
    content["frames"][1]["signals"][0][field] = value
    content["digest"] = _digest(content["bus_type"], content["frames"])
    kept.write_text(json.dumps(content), encoding="utf-8")
    assert kept_description(content["key"]) is None
    assert frame_facts(RigCodec(path)) == good


def test_no_home_to_keep_a_cache_in_costs_only_the_parse(monkeypatch):
    """Neither XDG_CACHE_HOME nor HOME, and no passwd entry: Path.home() raises."""
    import pathlib

    def no_home():
        raise RuntimeError("Could not determine home directory.")
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.setattr(pathlib.Path, "home", staticmethod(no_home))
    assert RigCodec(CONFIG / "closed_centre_ehps.dbc").frame("RIG_STATUS").length == 8


def test_a_cache_that_cannot_be_written_leaves_the_codec_as_it_is(tmp_path, monkeypatch):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    monkeypatch.setenv("XDG_CACHE_HOME", str(blocker))
    assert RigCodec(CONFIG / "closed_centre_ehps.dbc").frame("RIG_STATUS").length == 8


def test_a_bad_dbc_is_never_kept(own_cache, tmp_path):
    dbc = tmp_path / "rig.dbc"
    dbc.write_text((CONFIG / "closed_centre_ehps.dbc").read_text(encoding="cp1252")
                   .replace('BA_ "BusType" "CAN";', ""), encoding="cp1252")
    for _ in range(2):
        with pytest.raises(RigInputError, match="BusType"):
            RigCodec(dbc)
    assert not list(own_cache.glob("*.json"))


def test_the_cache_keeps_the_newest_descriptions_only(own_cache, tmp_path, monkeypatch):
    from rig.canbus import codec as codec_module
    monkeypatch.setattr(codec_module, "KEPT_DESCRIPTIONS", 3)
    text = (CONFIG / "closed_centre_ehps.dbc").read_text(encoding="cp1252")
    for i in range(5):
        dbc = tmp_path / f"rig{i}.dbc"
        dbc.write_text(text.replace('VERSION "ehps-rig 1"', f'VERSION "variant {i}"'),
                       encoding="cp1252")
        RigCodec(dbc)
    assert len(list(own_cache.glob("*.json"))) == 3


def test_a_setup_read_with_the_cache_warm_imports_no_cantools(own_cache, tmp_path):
    """What the cache is for: a replay's process starts without cantools (a third of the
    DBC's cost is its parse, the rest cantools' import)."""
    import os
    import subprocess
    import sys
    code = ("import sys; from rig.config import default_bench, RigSetup, default_scenario;"
            "b = default_bench('closed_centre_ehps'); RigSetup(b, default_scenario(b), {});"
            "print('cantools' in sys.modules)")
    env = dict(os.environ, XDG_CACHE_HOME=str(own_cache.parents[1]), **built_once())
    runs = [subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                           text=True, check=True).stdout.split() for _ in range(2)]
    assert runs == [["True"], ["False"]]


@pytest.mark.parametrize("path", ALL_DBCS, ids=lambda p: p.name)
def test_the_encoders_fast_path_ends_where_the_dbc_range_ends(path):
    """The encoders take their fast path for a frame whose raws all decode inside the DBC
    range, and the general path (saturation, the out-of-range flags) for any other: at the
    raws on either side of each signal's range ends and of its raw range's ends, and half
    a step either way of each, the bytes are the saturated raw's as cantools encodes them,
    the values and flags what decode gives back and a value past the DBC range as cantools
    decodes it."""
    codec, db = RigCodec(path), cantools.database.load_file(str(path))
    for f in codec.frames:
        msg = db.get_message_by_frame_id(f.frame_id)
        sigs = [msg.get_signal_by_name(name) for _k, name, *_ in f.signal_info()]
        mid = {s.name: round(((s.minimum + s.maximum) / 2 - s.offset) / s.scale)
               for s in sigs}
        for i, (key, name, *_rest) in enumerate(f.signal_info()):
            s = sigs[i]
            rmin = -(1 << (s.length - 1)) if s.is_signed else 0
            rmax = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
            ends = {round((s.minimum - s.offset) / s.scale),
                    round((s.maximum - s.offset) / s.scale), rmin, rmax}
            for raw in sorted({e + d for e in ends for d in (-1, 0, 1)}):
                for half in (-0.4, 0.0, 0.4):
                    raws = {**mid, name: raw}
                    values = [((raws[t.name] + (half if t is s else 0.0)) * t.scale
                               + t.offset) * fac for t, (_k, _n, _u, fac, *_r)
                              in zip(sigs, f.signal_info())]
                    held = {**raws, name: min(max(raw, rmin), rmax)}     # saturated
                    ref = db.encode_message(f.frame_id, {**held, "alive_counter": 5,
                                                         "crc8": 0}, scaling=False,
                                            strict=False)
                    ref = ref[:-1] + bytes((crc8_sae_j1850(f.id_bytes + ref[:-1]),))
                    data = f.encode_values(values, 5)
                    assert data == ref, (f.name, name, raw, half)
                    got, decoded, bad = f.encode_decoded(values, 5)
                    dec, _ctr, crc_ok, dec_bad = f.decode(data)
                    assert got == data and crc_ok and decoded == dec and bad == dec_bad
                    phys = db.decode_message(f.frame_id, data, decode_choices=False)[name]
                    past = phys < s.minimum - 1e-9 * abs(s.minimum) or \
                        phys > s.maximum + 1e-9 * abs(s.maximum)
                    assert (key in bad) == past, (f.name, name, raw, half, phys)
