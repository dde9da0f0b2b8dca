"""pyxcp's configuration for the firmware's XCP on CAN slave (its A2L: ``dbc/tlfm.a2l``).

It sets what the firmware fixes: the CAN IDs (``firmware_model.xcp_map``, the DBC's
``XcpCmd``, ``XcpRes``, ``XcpDaq0..3``), one DAQ list per CAN ID without an
identification byte (PID_OFF, so pyxcp maps each DAQ ID to its list), the bitrate (the
DBC's ``Baudrate``) and the seed-and-key function (``firmware_model.xcp_key``). The
interface and the channel are yours, on the command line (traitlets' ``--Class.trait``)::

    xcp-info -c dbc/pyxcp_conf.py --Can.interface=socketcan --Can.channel=can0
    xcp-info -c dbc/pyxcp_conf.py --Can.interface=udp_multicast \\
        --Can.channel=239.74.163.2 --Udp_Multicast.port=43113
    xcp-info -c dbc/pyxcp_conf.py --Can.interface=slcan --Can.channel=socket://127.0.0.1:5555

or in a configuration file of your own that loads this one first::

    load_subconfig("/path/to/tlfm-hil/dbc/pyxcp_conf.py")
    c.Transport.Can.interface = "pcan"
    c.Transport.Can.channel = "PCAN_USBBUS1"

It imports the project (``pip install -e .`` in the checkout, or ``PYTHONPATH``).
"""

from firmware_model import xcp_map
from firmware_model.xcp_key import seed_n_key

BITRATE = 1_000_000  # bit/s: the DBC's Baudrate (tests/tools/test_pyxcp_conf.py checks it)
TIMEOUT_S = 1.0  # a command's answer: the slave answers within a tick or two

c = get_config()  # type: ignore[name-defined]  # noqa: F821 (traitlets provides it)

c.Transport.layer = "CAN"
c.Transport.timeout = TIMEOUT_S
c.Transport.Can.can_id_master = xcp_map.XCP_CMD_ID
c.Transport.Can.can_id_slave = xcp_map.XCP_RES_ID
c.Transport.Can.daq_identifier = list(xcp_map.XCP_DAQ_IDS)
c.Transport.Can.pid_off = True
c.Transport.Can.bitrate = BITRATE
c.General.seed_n_key_function = seed_n_key
