"""The XCP slave (firmware_model.xcp) through FirmwareNode: each command's answer and errors,
the protection state machine, the commit point and the DAQ lists.

The C twin answers the same bytes (tests/firmware_model/test_c_twin.py's random sequences);
this file pins what the answers are, by the XCP standard's layouts and error names.
"""

import copy

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from firmware_model import codec, xcp, xcp_map
from firmware_model.fw_node import FirmwareNode
from firmware_model.params import PAPER_PARAMS
from firmware_model.smc_q15 import SmcLinkQ15, smc_init_q15
from firmware_model.supervisor import FW_RUN, FwConfig
from firmware_model.xcp_key import KEY_LEN, RESOURCE_CAL_PAG, RESOURCE_DAQ, seed_n_key

CMD = xcp_map.XCP_CMD_ID
OK = 0xFF
ERR = 0xFE
K_SW1 = xcp_map.cal_field("link1.k_sw")
K_SW2 = xcp_map.cal_field("link2.k_sw")


def node() -> FirmwareNode:
    return FirmwareNode(smc_init_q15(PAPER_PARAMS), FwConfig())


def send(fw: FirmwareNode, *cto: int) -> bytes:
    """One CTO to the node; its response (b"" when none)."""
    assert fw.on_frame(CMD, False, False, False, bytes(cto)) == 0
    replies = fw.reply()
    assert fw.reply() == []  # taken once
    if not replies:
        return b""
    ((can_id, data),) = replies
    assert can_id == xcp_map.XCP_RES_ID and len(data) == 8
    return data


def err(fw: FirmwareNode, *cto: int) -> int:
    res = send(fw, *cto)
    assert res[0] == ERR, res.hex()
    return res[1]


def ok(fw: FirmwareNode, *cto: int) -> bytes:
    res = send(fw, *cto)
    assert res[0] == OK, res.hex()
    return res


def le32(v: int) -> tuple[int, ...]:
    return tuple(v.to_bytes(4, "little"))


def unlock(fw: FirmwareNode, resource: int) -> None:
    seed = ok(fw, xcp.CMD_GET_SEED, 0, resource)
    assert seed[1] == 4
    ok(fw, xcp.CMD_UNLOCK, KEY_LEN, *seed_n_key(resource, seed[2:6]))


def session(fw: FirmwareNode) -> None:
    ok(fw, xcp.CMD_CONNECT, 0)
    unlock(fw, RESOURCE_CAL_PAG)
    unlock(fw, RESOURCE_DAQ)


def download(fw: FirmwareNode, address: int, data: bytes) -> bytes:
    ok(fw, xcp.CMD_SET_MTA, 0, 0, 0, *le32(address))
    return send(fw, xcp.CMD_DOWNLOAD, len(data), *data)


def good_tick(fw: FirmwareNode, k: int) -> list[tuple[int, bytes]]:
    for link in (1, 2):
        frame = codec.encode_sensor(link, k & 0x0F, 100, 200, 3)
        assert fw.on_frame(codec.SENSOR_ID[link], False, False, False, frame) == 0
    return fw.tick()


# -- session ----------------------------------------------------------------------------------


def test_disconnected_slave_answers_only_connect():
    fw = node()
    for cto in ([xcp.CMD_GET_STATUS], [xcp.CMD_SYNCH], [0x00], [xcp.CMD_DISCONNECT]):
        assert send(fw, *cto) == b""
    res = ok(fw, xcp.CMD_CONNECT, 0)
    # RESOURCE CAL/PAG|DAQ, COMM_MODE_BASIC (Intel, byte, optional info), MAX_CTO 8,
    # MAX_DTO 8, protocol and transport layer 1.
    assert res == bytes([OK, 0x05, 0x80, 8, 8, 0, 1, 1])


def test_connect_status_synch_comm_mode_and_disconnect():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    assert ok(fw, xcp.CMD_GET_STATUS) == bytes([OK, 0, 0x05, 0, 0, 0, 0, 0])  # both locked
    assert send(fw, xcp.CMD_SYNCH) == bytes([ERR, xcp.ERR_CMD_SYNCH, 0, 0, 0, 0, 0, 0])
    assert ok(fw, xcp.CMD_GET_COMM_MODE_INFO) == bytes([OK, 0, 0, 0, 0, 0, 0, 0x10])
    ok(fw, xcp.CMD_DISCONNECT)
    assert send(fw, xcp.CMD_GET_STATUS) == b""


def test_unknown_commands_and_short_ctos_get_the_standards_errors():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    for code in (0xC0, 0xF1, 0xEF, 0xED, 0xE3, 0xDF, 0xDB, 0xD8, 0x00):
        assert err(fw, code, 0, 0, 0) == xcp.ERR_CMD_UNKNOWN, hex(code)
    assert err(fw, xcp.CMD_SET_MTA, 0, 0, 0) == xcp.ERR_CMD_SYNTAX
    assert err(fw, xcp.CMD_GET_SEED, 0) == xcp.ERR_CMD_SYNTAX
    assert send(fw, *range(9)) == b""  # 9 bytes is no CTO
    assert fw.fw.rx_rejected == 0  # none of it reached fw_rx


def test_connect_accepts_the_short_frame_pyxcp_sends_and_refuses_an_empty_one():
    fw = node()
    assert send(fw) == b""
    assert send(fw, xcp.CMD_CONNECT) == bytes([ERR, xcp.ERR_CMD_SYNTAX, 0, 0, 0, 0, 0, 0])
    ok(fw, xcp.CMD_CONNECT, 0)


def test_get_id_points_the_mta_at_the_a2l_name():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    res = ok(fw, xcp.CMD_GET_ID, 1)
    length = int.from_bytes(res[4:8], "little")
    name = b""
    while len(name) < length:
        name += ok(fw, xcp.CMD_UPLOAD, min(7, length - len(name)))[1 : 1 + length - len(name)]
    assert name.decode() == xcp.ID_FILE
    res = ok(fw, xcp.CMD_GET_ID, 5)  # EPK: the A2L's CRC
    assert int.from_bytes(res[4:8], "little") == len(xcp.ID_CRC)
    for missing in (3, 4, 6, 7, 0xDB, 0xDC):  # pyxcp's id_scanner goes on after these
        assert err(fw, xcp.CMD_GET_ID, missing) == xcp.ERR_OUT_OF_RANGE


def test_transport_layer_commands_name_the_can_ids():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    res = ok(fw, xcp.CMD_TRANSPORT_LAYER, 0xFF, 0x58, 0x43, 0x50, 0)
    assert res[1:4] == b"XCP" and int.from_bytes(res[4:8], "little") == CMD
    res = ok(fw, xcp.CMD_TRANSPORT_LAYER, 0xFF, 0x58, 0x43, 0x50, 1)
    assert res[1:4] == bytes([0xA7, 0xBC, 0xAF])
    for daq, can_id in enumerate(xcp_map.XCP_DAQ_IDS):
        res = ok(fw, xcp.CMD_TRANSPORT_LAYER, 0xFE, daq, 0)
        assert res[1] == 1 and int.from_bytes(res[4:8], "little") == can_id
    assert err(fw, xcp.CMD_TRANSPORT_LAYER, 0xFE, xcp_map.MAX_DAQ, 0) == xcp.ERR_OUT_OF_RANGE
    assert err(fw, xcp.CMD_TRANSPORT_LAYER, 0x01) == xcp.ERR_CMD_UNKNOWN


# -- protection -----------------------------------------------------------------------------


def test_calibration_and_daq_are_locked_until_unlocked():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    assert err(fw, xcp.CMD_DOWNLOAD, 1, 0) == xcp.ERR_ACCESS_LOCKED
    assert err(fw, xcp.CMD_SET_CAL_PAGE, 0x03, 0, 0) == xcp.ERR_ACCESS_LOCKED
    assert err(fw, xcp.CMD_GET_CAL_PAGE, 0x01, 0) == xcp.ERR_ACCESS_LOCKED
    for code in (xcp.CMD_FREE_DAQ, xcp.CMD_ALLOC_DAQ, xcp.CMD_START_STOP_SYNCH):
        assert err(fw, code, 0, 0, 0) == xcp.ERR_ACCESS_LOCKED
    ok(fw, xcp.CMD_SHORT_UPLOAD, 2, 0, 0, *le32(K_SW1.address))  # reads are open
    ok(fw, xcp.CMD_GET_DAQ_PROCESSOR_INFO)
    unlock(fw, RESOURCE_CAL_PAG)
    assert ok(fw, xcp.CMD_GET_STATUS)[2] == RESOURCE_DAQ
    assert err(fw, xcp.CMD_FREE_DAQ) == xcp.ERR_ACCESS_LOCKED
    unlock(fw, RESOURCE_DAQ)
    assert ok(fw, xcp.CMD_GET_STATUS)[2] == 0
    ok(fw, xcp.CMD_FREE_DAQ)


def test_wrong_key_relocks_and_drops_the_session():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    seed = ok(fw, xcp.CMD_GET_SEED, 0, RESOURCE_CAL_PAG)[2:6]
    key = bytearray(seed_n_key(RESOURCE_CAL_PAG, seed))
    key[0] ^= 1
    assert err(fw, xcp.CMD_UNLOCK, KEY_LEN, *key) == xcp.ERR_ACCESS_LOCKED
    assert send(fw, xcp.CMD_GET_STATUS) == b""  # disconnected
    ok(fw, xcp.CMD_CONNECT, 0)
    assert err(fw, xcp.CMD_UNLOCK, KEY_LEN, *key) == xcp.ERR_SEQUENCE  # no seed pending


def test_a_key_is_good_for_its_own_seed_and_resource_only():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    seed1 = ok(fw, xcp.CMD_GET_SEED, 0, RESOURCE_CAL_PAG)[2:6]
    seed2 = ok(fw, xcp.CMD_GET_SEED, 0, RESOURCE_CAL_PAG)[2:6]
    assert seed1 != seed2  # a new seed each time
    assert err(fw, xcp.CMD_UNLOCK, KEY_LEN, *seed_n_key(RESOURCE_CAL_PAG, seed1)) == (
        xcp.ERR_ACCESS_LOCKED
    )
    ok(fw, xcp.CMD_CONNECT, 0)
    seed = ok(fw, xcp.CMD_GET_SEED, 0, RESOURCE_DAQ)[2:6]
    assert err(fw, xcp.CMD_UNLOCK, KEY_LEN, *seed_n_key(RESOURCE_CAL_PAG, seed)) == (
        xcp.ERR_ACCESS_LOCKED
    )


def test_get_seed_of_an_unlocked_or_unprotected_resource_has_length_0():
    fw = node()
    session(fw)
    assert ok(fw, xcp.CMD_GET_SEED, 0, RESOURCE_CAL_PAG)[1] == 0
    assert ok(fw, xcp.CMD_GET_SEED, 0, 0x10)[1] == 0  # PGM: not protected (not offered)
    assert err(fw, xcp.CMD_GET_SEED, 0, 0x05) == xcp.ERR_OUT_OF_RANGE  # two resources
    assert err(fw, xcp.CMD_GET_SEED, 2, 1) == xcp.ERR_OUT_OF_RANGE


def test_connect_relocks():
    fw = node()
    session(fw)
    ok(fw, xcp.CMD_CONNECT, 0)
    assert ok(fw, xcp.CMD_GET_STATUS)[2] == 0x05


@settings(max_examples=300)
@given(st.lists(st.binary(min_size=1, max_size=8), max_size=60))
def test_no_cto_sequence_without_the_key_unlocks_or_writes(ctos):
    """The protection state machine is never skipped: without a key from seed_n_key no
    sequence of CTOs unlocks anything or changes the calibration."""
    fw = node()
    before = copy.deepcopy(fw.fw.smc)
    ok(fw, xcp.CMD_CONNECT, 0)
    for cto in ctos:
        send(fw, *cto)
        if fw.fw.xcp.connected:
            assert fw.fw.xcp.locked == 0x05
        fw.tick()
    assert fw.fw.smc == before
    assert fw.fw.xcp.cal_work == fw.fw.xcp.cal_ref


# -- memory ---------------------------------------------------------------------------------


def test_reads_outside_the_map_are_refused():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    for addr, n in (
        (xcp_map.CAL_BASE - 1, 1),
        (xcp_map.CAL_BASE + xcp_map.CAL_SIZE - 1, 2),  # across the page's end
        (xcp_map.MEAS_BASE + xcp_map.MEAS_SIZE, 1),
        (xcp_map.ID_BASE + xcp_map.ID_SIZE - 3, 4),
        (0, 1),
        (0xFFFFFFFF, 1),
    ):
        assert err(fw, xcp.CMD_SHORT_UPLOAD, n, 0, 0, *le32(addr)) == xcp.ERR_ACCESS_DENIED
    assert err(fw, xcp.CMD_SHORT_UPLOAD, 8, 0, 0, *le32(xcp_map.CAL_BASE)) == (xcp.ERR_OUT_OF_RANGE)
    assert err(fw, xcp.CMD_SHORT_UPLOAD, 1, 0, 1, *le32(xcp_map.CAL_BASE)) == (
        xcp.ERR_OUT_OF_RANGE  # address extension
    )


def test_upload_reads_the_gains_and_advances_the_mta():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    ok(fw, xcp.CMD_SET_MTA, 0, 0, 0, *le32(xcp_map.CAL_BASE))
    page = b""
    while len(page) < xcp_map.CAL_SIZE:
        n = min(7, xcp_map.CAL_SIZE - len(page))
        page += ok(fw, xcp.CMD_UPLOAD, n)[1 : 1 + n]
    link = SmcLinkQ15(*([0] * 11))
    xcp._cal_link_get(bytearray(page), 0, link)
    assert link == fw.fw.smc.link1
    assert page[-1] == xcp_map.COMMIT_IDLE


def test_writes_outside_the_working_page_are_refused():
    fw = node()
    session(fw)
    for m in xcp_map.MEASUREMENTS:
        assert download(fw, m.address, bytes(1))[1] == xcp.ERR_WRITE_PROTECTED, m.name
    assert download(fw, xcp_map.ID_BASE, b"x")[1] == xcp.ERR_WRITE_PROTECTED
    assert download(fw, xcp_map.CAL_BASE - 2, bytes(2))[1] == xcp.ERR_ACCESS_DENIED
    assert download(fw, 0x08000000, bytes(2))[1] == xcp.ERR_ACCESS_DENIED
    ok(fw, xcp.CMD_SET_CAL_PAGE, 0x02, 0, 1)  # XCP access to the reference page
    assert download(fw, K_SW1.address, (500).to_bytes(2, "little"))[1] == (xcp.ERR_WRITE_PROTECTED)


def test_build_checksum_is_zlibs_crc32_of_the_range():
    import zlib

    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    ok(fw, xcp.CMD_SET_MTA, 0, 0, 0, *le32(xcp_map.CAL_BASE))
    res = ok(fw, xcp.CMD_BUILD_CHECKSUM, 0, 0, 0, *le32(xcp_map.CAL_SIZE))
    assert res[1] == 0x09  # XCP_CRC_32
    assert int.from_bytes(res[4:8], "little") == zlib.crc32(bytes(fw.fw.xcp.cal_work))
    ok(fw, xcp.CMD_SET_MTA, 0, 0, 0, *le32(xcp_map.CAL_BASE))
    assert err(fw, xcp.CMD_BUILD_CHECKSUM, 0, 0, 0, *le32(xcp_map.CAL_SIZE + 1)) == (
        xcp.ERR_ACCESS_DENIED
    )


def test_cal_pages():
    fw = node()
    session(fw)
    assert ok(fw, xcp.CMD_GET_CAL_PAGE, 0x01, 0)[3] == 0
    ok(fw, xcp.CMD_SET_CAL_PAGE, 0x02, 0, 1)
    assert ok(fw, xcp.CMD_GET_CAL_PAGE, 0x02, 0)[3] == 1
    assert ok(fw, xcp.CMD_GET_CAL_PAGE, 0x01, 0)[3] == 0
    assert err(fw, xcp.CMD_SET_CAL_PAGE, 0x01, 0, 1) == xcp.ERR_PAGE_NOT_VALID  # ECU: page 0
    assert err(fw, xcp.CMD_SET_CAL_PAGE, 0x02, 0, 2) == xcp.ERR_PAGE_NOT_VALID
    assert err(fw, xcp.CMD_SET_CAL_PAGE, 0x02, 1, 0) == xcp.ERR_SEGMENT_NOT_VALID
    assert err(fw, xcp.CMD_SET_CAL_PAGE, 0x00, 0, 0) == xcp.ERR_MODE_NOT_VALID
    assert err(fw, xcp.CMD_GET_CAL_PAGE, 0x03, 0) == xcp.ERR_MODE_NOT_VALID


# -- calibration: the commit point ----------------------------------------------------------


def commit(fw: FirmwareNode) -> bytes:
    return download(fw, xcp_map.CAL_COMMIT, bytes([xcp_map.COMMIT_REQUEST]))


def test_a_committed_set_runs_from_the_next_tick_whole():
    fw = node()
    session(fw)
    k = 0
    while fw.fw.state != FW_RUN:
        good_tick(fw, k)
        k += 1
    assert download(fw, K_SW1.address, (500).to_bytes(2, "little"))[0] == OK
    assert download(fw, K_SW2.address, (600).to_bytes(2, "little"))[0] == OK
    assert (fw.fw.smc.link1.k_sw, fw.fw.smc.link2.k_sw) == (328, 328)  # staged, not running
    good_tick(fw, k)
    assert (fw.fw.smc.link1.k_sw, fw.fw.smc.link2.k_sw) == (328, 328)  # no commit: nothing
    assert commit(fw)[0] == OK
    assert (fw.fw.smc.link1.k_sw, fw.fw.smc.link2.k_sw) == (328, 328)  # until the boundary
    ref = FirmwareNode(smc_init_q15(PAPER_PARAMS), FwConfig())
    ref.fw = copy.deepcopy(fw.fw)
    ref.fw.smc.link1.k_sw = 500
    ref.fw.smc.link2.k_sw = 600
    ref.fw.xcp.cal_work[xcp_map.CAL_COMMIT - xcp_map.CAL_BASE] = 0  # the reference: no XCP
    assert good_tick(fw, k + 1) == good_tick(ref, k + 1)  # this tick ran on the new set
    assert (fw.fw.smc.link1.k_sw, fw.fw.smc.link2.k_sw) == (500, 600)
    assert fw.fw.xcp.cal_commits == 1
    assert ok(fw, xcp.CMD_SHORT_UPLOAD, 1, 0, 0, *le32(xcp_map.CAL_COMMIT))[1] == 0  # taken


def test_out_of_range_values_are_refused_and_never_applied():
    fw = node()
    session(fw)
    before = bytes(fw.fw.xcp.cal_work)
    for name, raw in (("link1.k_sw", 0), ("link1.thd_rshift", 31), ("link2.bl_rshift", 63)):
        f = xcp_map.cal_field(name)
        size = xcp_map.CTYPES[f.spec.ctype].size
        res = download(fw, f.address, raw.to_bytes(size, "little"))
        assert res[1] == xcp.ERR_OUT_OF_RANGE, name
    res = download(fw, K_SW1.address, (-5).to_bytes(2, "little", signed=True))
    assert res[1] == xcp.ERR_OUT_OF_RANGE
    assert bytes(fw.fw.xcp.cal_work) == before
    # both surface shifts set: each field in range, the set refused at the commit
    assert download(fw, xcp_map.cal_field("link1.zeta_lshift").address, b"\x02")[0] == OK
    assert commit(fw)[1] == xcp.ERR_OUT_OF_RANGE
    fw.tick()
    assert fw.fw.smc.link1.zeta_lshift == 0 and fw.fw.xcp.cal_commits == 0


def test_partial_fields_padding_and_the_commit_byte():
    fw = node()
    session(fw)
    assert download(fw, K_SW1.address + 1, b"\x01")[1] == xcp.ERR_ACCESS_DENIED  # inside
    assert download(fw, K_SW1.address, b"\x01")[1] == xcp.ERR_ACCESS_DENIED  # half of it
    pad = xcp_map.CAL_BASE + 3
    assert download(fw, pad, b"\x01")[1] == xcp.ERR_OUT_OF_RANGE  # padding: 0 only
    assert download(fw, pad, b"\x00")[0] == OK
    assert commit(fw)[0] == OK
    assert download(fw, K_SW1.address, b"\x00\x02")[1] == xcp.ERR_CMD_BUSY  # set waits
    assert download(fw, xcp_map.CAL_COMMIT, b"\x00")[0] == OK  # cancelled
    fw.tick()
    assert fw.fw.xcp.cal_commits == 0
    assert download(fw, xcp_map.CAL_COMMIT, b"\x02")[1] == xcp.ERR_OUT_OF_RANGE


def test_a_whole_page_pushed_as_pyxcp_does_commits_in_its_last_download():
    fw = node()
    session(fw)
    page = bytearray(fw.fw.xcp.cal_work)
    page[K_SW1.address - xcp_map.CAL_BASE : K_SW1.address - xcp_map.CAL_BASE + 2] = (777).to_bytes(
        2, "little"
    )
    page[-1] = xcp_map.COMMIT_REQUEST
    ok(fw, xcp.CMD_SET_MTA, 0, 0, 0, *le32(xcp_map.CAL_BASE))
    for i in range(0, len(page), 6):
        ok(fw, xcp.CMD_DOWNLOAD, len(page[i : i + 6]), *page[i : i + 6])
    fw.tick()
    assert fw.fw.smc.link1.k_sw == 777


@pytest.mark.parametrize("interruption", ["lost", "disconnect", "reset", "connect"])
def test_an_interrupted_download_leaves_the_previous_set_running(interruption):
    fw = node()
    session(fw)
    assert download(fw, K_SW1.address, (400).to_bytes(2, "little"))[0] == OK
    assert commit(fw)[0] == OK
    fw.tick()
    running = copy.deepcopy(fw.fw.smc)  # the previous set: k_sw 400
    assert running.link1.k_sw == 400
    assert download(fw, K_SW1.address, (900).to_bytes(2, "little"))[0] == OK  # half a set
    if interruption == "disconnect":
        ok(fw, xcp.CMD_DISCONNECT)
    elif interruption == "connect":
        ok(fw, xcp.CMD_CONNECT, 0)
    elif interruption == "reset":  # RigControl RESET
        fw.on_frame(codec.CONTROL_ID, False, False, False, bytes([3, 0, 0, 0, 0, 0, 0, 0]))
    # "lost": the K_SW2 DOWNLOAD and the commit never arrive
    for _ in range(3):
        fw.tick()
    assert fw.fw.smc.link1 == running.link1 and fw.fw.smc.link2 == running.link2
    if interruption in ("disconnect", "connect"):  # the staged half is dropped
        assert fw.fw.xcp.cal_work == fw.fw.xcp.cal_run


@settings(max_examples=300)
@given(
    st.lists(
        st.tuples(st.sampled_from(xcp_map.CAL_FIELDS), st.integers(-40000, 70000)), max_size=12
    ),
    st.data(),
    st.sampled_from(["lost", "disconnect", "reset", "connect"]),
)
def test_property_no_half_set_ever_runs(writes, data, interruption):
    """A download (field writes, then the commit byte) cut anywhere: the controller runs the
    set it ran before, or, once the commit got through, the whole new one; never a mix."""
    fw = node()
    session(fw)
    before = copy.deepcopy(fw.fw.smc)
    ctos = []
    for f, value in writes:
        size = xcp_map.CTYPES[f.spec.ctype].size
        ctos.append((f.address, (value & ((1 << (8 * size)) - 1)).to_bytes(size, "little")))
    ctos.append((xcp_map.CAL_COMMIT, bytes([xcp_map.COMMIT_REQUEST])))
    cut = data.draw(st.integers(0, len(ctos)))
    committed = None
    for address, payload in ctos[:cut]:
        if download(fw, address, payload)[0] == OK and address == xcp_map.CAL_COMMIT:
            committed = copy.deepcopy(fw.fw.smc)
            xcp._cal_link_get(fw.fw.xcp.cal_work, 0, committed.link1)
            xcp._cal_link_get(fw.fw.xcp.cal_work, xcp_map.LINK_SIZE, committed.link2)
    if interruption == "disconnect":
        ok(fw, xcp.CMD_DISCONNECT)
    elif interruption == "connect":
        ok(fw, xcp.CMD_CONNECT, 0)
    elif interruption == "reset":
        fw.on_frame(codec.CONTROL_ID, False, False, False, bytes([3, 0, 0, 0, 0, 0, 0, 0]))
    fw.tick()
    runs = (fw.fw.smc.link1, fw.fw.smc.link2)
    if committed is None:
        assert runs == (before.link1, before.link2)
    else:
        assert runs == (committed.link1, committed.link2)


# -- DAQ --------------------------------------------------------------------------------------


def daq_list(fw: FirmwareNode, entries: list[tuple[int, int]], mode: int = 0) -> int:
    """One DAQ list of one ODT: FREE, ALLOC, WRITE each entry (address, size), START."""
    ok(fw, xcp.CMD_FREE_DAQ)
    ok(fw, xcp.CMD_ALLOC_DAQ, 0, 1, 0)
    ok(fw, xcp.CMD_ALLOC_ODT, 0, 0, 0, 1)
    ok(fw, xcp.CMD_ALLOC_ODT_ENTRY, 0, 0, 0, 0, len(entries))
    ok(fw, xcp.CMD_SET_DAQ_PTR, 0, 0, 0, 0, 0)
    for address, size in entries:
        ok(fw, xcp.CMD_WRITE_DAQ, 0xFF, size, 0, *le32(address))
    ok(fw, xcp.CMD_SET_DAQ_LIST_MODE, mode, 0, 0, 0, 0, 1, 0)
    return ok(fw, xcp.CMD_START_STOP_DAQ_LIST, 1, 0, 0)[1]


def test_dtos_carry_the_ticks_values_after_the_torque_frame():
    fw = node()
    session(fw)
    u1 = xcp_map.measurement("u1")
    s1 = xcp_map.measurement("s1")
    assert daq_list(fw, [(u1.address, 2), (s1.address, 4)]) == 0  # FIRST_PID
    for k in range(5):
        frames = good_tick(fw, k)
        assert frames[0][0] == codec.TORQUE_ID
        (daq_id, dto) = frames[-1]
        assert daq_id == xcp_map.XCP_DAQ_IDS[0] and dto[0] == 0  # PID
        assert int.from_bytes(dto[1:3], "little", signed=True) == fw.last.u1
        assert int.from_bytes(dto[3:7], "little", signed=True) == fw.last.s1
    assert fw.last.s1 != 0 and fw.last.u1 != 0


def test_pid_off_dtos_have_no_pid():
    fw = node()
    session(fw)
    ticks = xcp_map.measurement("ticks")
    daq_list(fw, [(ticks.address, 4)], mode=xcp.MODE_PID_OFF)
    frames = good_tick(fw, 0)
    assert int.from_bytes(frames[-1][1][:4], "little") == fw.fw.ticks


def test_allocation_beyond_the_dtos_a_tick_may_send_is_refused():
    fw = FirmwareNode(smc_init_q15(PAPER_PARAMS), FwConfig(xcp_max_dto=2))
    session(fw)
    ok(fw, xcp.CMD_FREE_DAQ)
    ok(fw, xcp.CMD_ALLOC_DAQ, 0, 2, 0)
    ok(fw, xcp.CMD_ALLOC_ODT, 0, 0, 0, 1)
    assert err(fw, xcp.CMD_ALLOC_ODT, 0, 1, 0, 2) == xcp.ERR_MEMORY_OVERFLOW
    ok(fw, xcp.CMD_ALLOC_ODT, 0, 1, 0, 1)
    assert err(fw, xcp.CMD_ALLOC_DAQ, 0, 1, 0) == xcp.ERR_SEQUENCE
    assert err(fw, xcp.CMD_ALLOC_DAQ, 0, 1, 0) == xcp.ERR_SEQUENCE
    ok(fw, xcp.CMD_FREE_DAQ)
    assert err(fw, xcp.CMD_ALLOC_DAQ, 0, 5, 0) == xcp.ERR_MEMORY_OVERFLOW


def test_daq_sequence_and_configuration_errors():
    fw = node()
    session(fw)
    assert err(fw, xcp.CMD_ALLOC_ODT, 0, 0, 0, 1) == xcp.ERR_SEQUENCE  # before ALLOC_DAQ
    ok(fw, xcp.CMD_FREE_DAQ)
    assert err(fw, xcp.CMD_ALLOC_ODT_ENTRY, 0, 0, 0, 0, 1) == xcp.ERR_SEQUENCE
    ok(fw, xcp.CMD_ALLOC_DAQ, 0, 1, 0)
    assert err(fw, xcp.CMD_ALLOC_ODT, 0, 1, 0, 1) == xcp.ERR_OUT_OF_RANGE  # list 1 of 1
    ok(fw, xcp.CMD_ALLOC_ODT, 0, 0, 0, 1)
    ok(fw, xcp.CMD_ALLOC_ODT_ENTRY, 0, 0, 0, 0, 2)
    assert err(fw, xcp.CMD_WRITE_DAQ, 0xFF, 2, 0, *le32(xcp_map.MEAS_BASE)) == xcp.ERR_SEQUENCE
    ok(fw, xcp.CMD_SET_DAQ_PTR, 0, 0, 0, 0, 0)
    assert err(fw, xcp.CMD_WRITE_DAQ, 3, 2, 0, *le32(xcp_map.MEAS_BASE)) == xcp.ERR_OUT_OF_RANGE
    assert err(fw, xcp.CMD_WRITE_DAQ, 0xFF, 2, 0, *le32(0)) == xcp.ERR_ACCESS_DENIED
    ok(fw, xcp.CMD_WRITE_DAQ, 0xFF, 4, 0, *le32(xcp_map.MEAS_BASE))
    assert err(fw, xcp.CMD_WRITE_DAQ, 0xFF, 5, 0, *le32(xcp_map.MEAS_BASE)) == (
        xcp.ERR_DAQ_CONFIG  # 4 + 5 bytes do not fit a DTO
    )
    assert err(fw, xcp.CMD_START_STOP_DAQ_LIST, 1, 0, 0) == xcp.ERR_DAQ_CONFIG  # unwritten
    assert err(fw, xcp.CMD_SET_DAQ_LIST_MODE, 0, 0, 0, 1, 0, 1, 0) == xcp.ERR_OUT_OF_RANGE
    assert err(fw, xcp.CMD_SET_DAQ_LIST_MODE, 0, 0, 0, 0, 0, 2, 0) == xcp.ERR_OUT_OF_RANGE
    assert err(fw, xcp.CMD_SET_DAQ_LIST_MODE, 0x10, 0, 0, 0, 0, 1, 0) == xcp.ERR_MODE_NOT_VALID


def test_select_and_synch_start_and_stop_lists():
    fw = node()
    session(fw)
    ok(fw, xcp.CMD_FREE_DAQ)
    ok(fw, xcp.CMD_ALLOC_DAQ, 0, 1, 0)
    ok(fw, xcp.CMD_ALLOC_ODT, 0, 0, 0, 1)
    ok(fw, xcp.CMD_ALLOC_ODT_ENTRY, 0, 0, 0, 0, 1)
    ok(fw, xcp.CMD_SET_DAQ_PTR, 0, 0, 0, 0, 0)
    ok(fw, xcp.CMD_WRITE_DAQ, 0xFF, 1, 0, *le32(xcp_map.measurement("state").address))
    ok(fw, xcp.CMD_START_STOP_DAQ_LIST, 2, 0, 0)  # select
    assert len(fw.tick()) == 1  # selected, not running
    ok(fw, xcp.CMD_START_STOP_SYNCH, 1)
    assert ok(fw, xcp.CMD_GET_STATUS)[1] == 0x40  # DAQ running
    assert len(fw.tick()) == 2
    ok(fw, xcp.CMD_START_STOP_SYNCH, 0)
    assert len(fw.tick()) == 1
    assert err(fw, xcp.CMD_START_STOP_SYNCH, 3) == xcp.ERR_MODE_NOT_VALID


def test_daq_information_and_clock():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)
    # dynamic, PID_OFF; 4 lists, 1 event, MIN_DAQ 0, key byte 0
    assert ok(fw, xcp.CMD_GET_DAQ_PROCESSOR_INFO) == bytes([OK, 0x21, 4, 0, 1, 0, 0, 0])
    assert ok(fw, xcp.CMD_GET_DAQ_RESOLUTION_INFO) == bytes([OK, 1, 7, 1, 0, 0, 0, 0])
    res = ok(fw, xcp.CMD_GET_DAQ_EVENT_INFO, 0, 0, 0)
    assert res == bytes([OK, 0x84, 4, 4, 1, 6, 0xFF, 0])  # DAQ, 1 ms, name "tick"
    assert ok(fw, xcp.CMD_UPLOAD, 4)[1:5] == b"tick"
    assert err(fw, xcp.CMD_GET_DAQ_EVENT_INFO, 0, 1, 0) == xcp.ERR_OUT_OF_RANGE
    fw.tick()
    fw.tick()
    assert int.from_bytes(ok(fw, xcp.CMD_GET_DAQ_CLOCK)[4:8], "little") == 2


# -- the node -------------------------------------------------------------------------------


def test_xcp_frames_never_reach_fw_rx():
    fw = node()
    for can_id in (xcp_map.XCP_CMD_ID, xcp_map.XCP_RES_ID, *xcp_map.XCP_DAQ_IDS):
        assert fw.on_frame(can_id, False, False, False, bytes(8)) == 0
    assert fw.fw.rx_rejected == 0 and fw.fw.rx_ok == 0
    # an extended or remote frame on the command ID is no XCP frame: fw_rx rejects it
    assert fw.on_frame(CMD, True, False, False, bytes([xcp.CMD_CONNECT, 0])) != 0
    assert fw.reply() == []


def test_the_slave_answers_in_every_firmware_state():
    fw = node()
    ok(fw, xcp.CMD_CONNECT, 0)  # INIT, before any tick
    k = 0
    while fw.fw.state != FW_RUN:
        good_tick(fw, k)
        k += 1
    ok(fw, xcp.CMD_GET_STATUS)  # RUN
    for _ in range(5):
        fw.tick()  # no samples: the watchdog trips
    assert fw.fw.state == 2
    ok(fw, xcp.CMD_GET_STATUS)  # FAULT
    assert (
        ok(fw, xcp.CMD_SHORT_UPLOAD, 1, 0, 0, *le32(xcp_map.measurement("state").address))[1] == 2
    )


def test_seed_n_key_refuses_what_the_slave_never_sends():
    with pytest.raises(ValueError, match="seed has 3 bytes"):
        seed_n_key(RESOURCE_CAL_PAG, b"abc")
    with pytest.raises(ValueError, match="not locked"):
        seed_n_key(0x10, b"abcd")
    assert seed_n_key(RESOURCE_CAL_PAG, b"abcd") != seed_n_key(RESOURCE_DAQ, b"abcd")
