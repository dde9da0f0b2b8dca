"""Signal formats: the firmware's header of Q15 full scales.

Every signal that crosses the firmware boundary is a signed 16-bit Q15 raw
value ``raw`` standing for ``raw * FS / 32768`` in SI units, so its LSB is
``FS / 32768``. Every full scale is a power of two, so the LSB (and the DBC
factor that mirrors it) is exact in binary and in decimal, and rescaling by a
full scale is a shift in C.

The DBC (``dbc/tlfm.dbc``) is the wire contract and repeats these factors; a
test keeps the two in agreement. The firmware never parses the DBC.

Choice of each full scale (paper's 15 s run, Table 1 parameters):

``TH_FS_RAD = 4 rad``
    Joint angle. The paper's run peaks near 0.06 rad; a real joint turns
    +-180 deg (pi rad), so 4 rad covers the whole joint range with 27 %
    headroom. LSB 122 urad (0.007 deg), finer than a 12-bit encoder.
``THD_FS_RAD_S = 4 rad/s``
    Joint rate. The paper starts at 0.1 rad/s; a lab-scale flexible arm
    slews at 1-2 rad/s, so 4 rad/s leaves a factor 2 over a brisk slew and
    40x over the paper. LSB 122 urad/s.
``PH_FS_RAD = 0.125 rad``
    Link deflection (the paper calls it "m", but with k in N m/rad eqs. 1-2
    make it an angle). The paper's deflection stays below 1e-4 rad; a
    flexible link that bends more than 7 deg is broken, not vibrating.
    LSB 3.8 urad.
``U_FS_NM = 1 N m``
    Joint torque. The paper's peak command is 0.19 N m at t = 0; a small
    geared DC servo delivers well under 1 N m continuous, and the actuator
    limit (a controller parameter, default 0.5 N m) sits inside this range.
    LSB 30.5 uN m, 1/328 of the switching gain K = 0.01 N m.
"""

__all__ = [
    "PH_FS_RAD",
    "PH_LSB_RAD",
    "Q15_MAX",
    "Q15_MIN",
    "Q15_ONE",
    "SIGNALS",
    "THD_FS_RAD_S",
    "THD_LSB_RAD_S",
    "TH_FS_RAD",
    "TH_LSB_RAD",
    "U_FS_NM",
    "U_LSB_NM",
    "SignalFormat",
]

from typing import NamedTuple

Q15_MAX = 32767  # int16 max
Q15_MIN = -32768  # int16 min
Q15_ONE = 32768  # 2**15: the raw value that would be +1.0 FS (not representable in int16)

TH_FS_RAD = 4.0  # joint angle full scale, rad
THD_FS_RAD_S = 4.0  # joint rate full scale, rad/s
PH_FS_RAD = 0.125  # link deflection full scale, rad
U_FS_NM = 1.0  # joint torque full scale, N m

TH_LSB_RAD = TH_FS_RAD / Q15_ONE  # 2**-13 rad
THD_LSB_RAD_S = THD_FS_RAD_S / Q15_ONE  # 2**-13 rad/s
PH_LSB_RAD = PH_FS_RAD / Q15_ONE  # 2**-18 rad
U_LSB_NM = U_FS_NM / Q15_ONE  # 2**-15 N m


class SignalFormat(NamedTuple):
    """One Q15 signal: its full scale, LSB and SI unit."""

    name: str
    full_scale: float
    lsb: float
    unit: str


SIGNALS: dict[str, SignalFormat] = {
    "theta": SignalFormat("theta", TH_FS_RAD, TH_LSB_RAD, "rad"),
    "theta_dot": SignalFormat("theta_dot", THD_FS_RAD_S, THD_LSB_RAD_S, "rad/s"),
    "phi": SignalFormat("phi", PH_FS_RAD, PH_LSB_RAD, "rad"),
    "torque": SignalFormat("torque", U_FS_NM, U_LSB_NM, "N m"),
}
