"""The controller metrics a control engineer reads, per link: settling, overshoot, the
integral of |S|, chattering and actuator saturation.

Computed twice, from the same definitions: `link_metrics` on a whole trace (numpy) and
`LinkRunning` a row at a time, in constant memory (the rig's streamed metrics). Both make
the same floating-point operations in the same order, so a streamed run reports exactly
the whole-trace values, for a complete run and for any prefix of one.

Definitions (link i; row n holds the state at t = (n + 1) dt and the torque held during
tick n; the reference is theta = 0, where the controller drives both joints):

``theta{i}_peak_rad``
    The largest |theta_i| of the run, rad.
``theta{i}_overshoot_rad``, ``theta{i}_overshoot_percent``
    The largest |theta_i| on the side of 0 opposite to the first non-zero excursion,
    rad, and as a percentage of the largest |theta_i| on the excursion's side (0 when
    theta_i never crosses 0).
``theta{i}_settling_s``, ``theta{i}_settling_band_rad``
    The band is `ControlSpec.settling_band` (rad) or, when that is None, 2 %
    (`SETTLING_FRACTION`) of ``theta{i}_peak_rad``. The settling time is the time of the
    last row with |theta_i| outside the band (after it every row is inside; a NaN is
    outside): 0.0 when no row is outside, None (JSON null) when the last row is.
``s{i}_abs_integral``
    The sum over the rows of |S_i| dt, S_i = theta_i' + zeta theta_i (docs/paper.md, the
    surface the firmware switches on), rad. The trace does not record the firmware's Q15
    S: this is S in float64 from the trace's states and the controller's zeta; the
    rows are added in order (``np.add.accumulate``).
``u{i}_sign_changes``, ``u{i}_sign_changes_per_s``
    Rows whose torque u_i is non-zero with the opposite sign of the last non-zero torque
    before it (a zero torque is skipped), and that count per second of run.
``u{i}_saturated_s``
    Rows with |u_i| >= u_max - 1/2 torque LSB (2^-16 N m), times dt, s: the torque at the
    actuator limit as the Q15 firmware quantises it (a clipped q15 torque is the limit in
    whole LSB, within half an LSB of u_max; an unclipped one is at least an LSB below).
"""

__all__ = [
    "CONTROL_KEYS",
    "SETTLING_FRACTION",
    "ControlSpec",
    "LinkRunning",
    "control_metrics",
    "link_metrics",
]

from dataclasses import dataclass

import numpy as np

from firmware_model.formats import U_LSB_NM
from firmware_model.params import PAPER_PARAMS

SETTLING_FRACTION = 0.02  # the settling band without an absolute one: 2 % of the peak |theta|
_LINK_KEYS = (
    "theta{}_peak_rad", "theta{}_overshoot_rad", "theta{}_overshoot_percent",
    "theta{}_settling_s", "theta{}_settling_band_rad", "s{}_abs_integral",
    "u{}_sign_changes", "u{}_sign_changes_per_s", "u{}_saturated_s",
)  # fmt: skip
CONTROL_KEYS = tuple(k.format(i) for i in (1, 2) for k in _LINK_KEYS)
# Per link: the columns of the trace row (x + u, 10 values) that hold theta, theta', u.
_LINK_COLUMNS = ((0, 1, 8), (4, 5, 9))


@dataclass(frozen=True)
class ControlSpec:
    """What the controller metrics need to know of the controller.

    Attributes
    ----------
    zeta : float
        Surface slope in S = theta' + zeta theta, 1/s.
    u_max : float
        Actuator limit, N m.
    settling_band : float or None
        Absolute settling band on |theta|, rad; None: `SETTLING_FRACTION` of the peak.
    """

    zeta: float = PAPER_PARAMS.zeta
    u_max: float = PAPER_PARAMS.u_max
    settling_band: float | None = None

    @property
    def saturated_at(self) -> float:
        """|u| from which a torque counts as saturated, N m."""
        return self.u_max - 0.5 * U_LSB_NM


Metrics = dict[str, float | int | None]


def _results(
    i: int,
    n: int,
    dt: float,
    peaks: tuple[float, float, float],
    band: float,
    last_out: int,
    s_sum: float,
    changes: int,
    saturated: int,
) -> Metrics:
    """The metrics of link i from the counters both implementations keep."""
    peak, first_side, other_side = peaks
    if last_out < 0:
        settling: float | None = 0.0
    elif last_out == n - 1:
        settling = None  # outside the band at the end: not settled within the run
    else:
        settling = (last_out + 1) * dt
    duration = n * dt
    return {
        f"theta{i}_peak_rad": peak,
        f"theta{i}_overshoot_rad": other_side,
        f"theta{i}_overshoot_percent": 100.0 * other_side / first_side if first_side else 0.0,
        f"theta{i}_settling_s": settling,
        f"theta{i}_settling_band_rad": band,
        f"s{i}_abs_integral": s_sum * dt,
        f"u{i}_sign_changes": changes,
        f"u{i}_sign_changes_per_s": changes / duration if duration > 0 else 0.0,
        f"u{i}_saturated_s": saturated * dt,
    }


def _side_peaks(th: np.ndarray) -> tuple[float, float]:
    """Largest |theta| on the first excursion's side, and on the other side."""
    pos, neg = th[th > 0], th[th < 0]
    up = float(pos.max()) if pos.size else 0.0
    down = float(-neg.min()) if neg.size else 0.0
    signed = th[(th > 0) | (th < 0)]
    if signed.size and signed[0] < 0:
        return down, up
    return up, down


def link_metrics(
    i: int, th: np.ndarray, thd: np.ndarray, u: np.ndarray, dt: float, spec: ControlSpec
) -> Metrics:
    """Link i's metrics (keys ``theta{i}_...``, ``s{i}_...``, ``u{i}_...``) of a whole trace.

    Parameters
    ----------
    i : int
        Link number, 1 or 2 (names the keys).
    th, thd, u : ndarray, shape (n,), n >= 1
        theta (rad), theta' (rad/s) and the torque (N m) of each row.
    dt : float
        Tick, s.
    spec : ControlSpec
    """
    a = np.abs(th)
    finite = ~np.isnan(a)
    peak = float(a.max(initial=0.0, where=finite))
    band = spec.settling_band if spec.settling_band is not None else SETTLING_FRACTION * peak
    outside = np.flatnonzero(~(a <= band))
    last_out = int(outside[-1]) if outside.size else -1
    with np.errstate(over="ignore", invalid="ignore"):  # inf and nan, as Python's floats
        s_abs = np.abs(thd + spec.zeta * th)
        s_sum = float(np.add.accumulate(s_abs)[-1])
    signs = np.sign(u[(u > 0) | (u < 0)])
    changes = int(np.count_nonzero(signs[1:] != signs[:-1]))
    saturated = int(np.count_nonzero(np.abs(u) >= spec.saturated_at))
    first, other = _side_peaks(th)
    return _results(i, len(th), dt, (peak, first, other), band, last_out, s_sum, changes, saturated)


def control_metrics(x: np.ndarray, u: np.ndarray, dt: float, spec: ControlSpec) -> Metrics:
    """Both links' metrics of a whole trace (x: (n, 8) states, u: (n, 2) torques)."""
    out: Metrics = {}
    for i, (c_th, c_thd, c_u) in enumerate(_LINK_COLUMNS, start=1):
        out.update(link_metrics(i, x[:, c_th], x[:, c_thd], u[:, c_u - 8], dt, spec))
    return out


class LinkRunning:
    """`link_metrics` of one link, fed a row at a time, in constant memory.

    The settling time is tracked as the last row outside the band. With the band 2 % of
    the peak, a row that raises the peak is outside any band the peak sets (a > 0.02 a),
    so the last row outside the final band is the last row that was outside the band of
    its time: no row needs to be kept.
    """

    def __init__(self, i: int, spec: ControlSpec) -> None:
        self.i = i
        self.spec = spec
        self.zeta = spec.zeta
        self.band = spec.settling_band
        self.sat_at = spec.saturated_at
        self.n = 0
        self.peak = 0.0
        self.up = 0.0  # largest theta > 0
        self.down = 0.0  # largest -theta, theta < 0
        self.first_sign = 0
        self.last_out = -1
        self.s_sum = 0.0
        self.u_sign = 0
        self.changes = 0
        self.saturated = 0

    def add(self, th: float, thd: float, u: float) -> None:
        # Every row of the rig's timed loop comes here: plain comparisons, one call.
        n = self.n
        self.n = n + 1
        self._angle(n, th)
        self.s_sum += abs(thd + self.zeta * th)
        if u > 0 or u < 0:
            sign = 1 if u > 0 else -1
            if sign != self.u_sign:
                if self.u_sign:
                    self.changes += 1
                self.u_sign = sign
        if abs(u) >= self.sat_at:
            self.saturated += 1

    def add_rows(self, th: np.ndarray, thd: np.ndarray, u: np.ndarray) -> None:
        """`add` of each row of a block, in order, with numpy: the same state after it,
        bit for bit (every operation is `add`'s, on the same doubles, in its order)."""
        n0, k = self.n, len(th)
        if not k:
            return
        self.n = n0 + k
        a = np.abs(th)
        # the peak of each row's time (fmax: a NaN never raises it, as `a > peak` does not)
        run = np.fmax.accumulate(np.concatenate(([self.peak], a)))[1:]
        self.peak = float(run[-1])
        pos, neg = th[th > 0], a[th < 0]
        if pos.size:
            self.up = max(self.up, float(pos.max()))
        if neg.size:
            self.down = max(self.down, float(neg.max()))
        if not self.first_sign:
            signed = th[(th > 0) | (th < 0)]
            if signed.size:
                self.first_sign = 1 if signed[0] > 0 else -1
        band = SETTLING_FRACTION * run if self.band is None else self.band
        outside = np.flatnonzero(~(a <= band))
        if outside.size:
            self.last_out = n0 + int(outside[-1])
        with np.errstate(over="ignore", invalid="ignore"):  # inf and nan, as Python's floats
            s_abs = np.abs(thd + self.zeta * th)
            self.s_sum = float(np.add.accumulate(np.concatenate(([self.s_sum], s_abs)))[-1])
        signs = np.where(u[(u > 0) | (u < 0)] > 0, 1, -1)
        if signs.size:
            seq = np.concatenate(([self.u_sign], signs)) if self.u_sign else signs
            self.changes += int(np.count_nonzero(seq[1:] != seq[:-1]))
            self.u_sign = int(signs[-1])
        self.saturated += int(np.count_nonzero(np.abs(u) >= self.sat_at))

    def _angle(self, n: int, th: float) -> None:
        a = abs(th)
        if a > self.peak:
            self.peak = a
        if th > 0:
            if th > self.up:
                self.up = th
            if not self.first_sign:
                self.first_sign = 1
        elif th < 0:
            if a > self.down:
                self.down = a
            if not self.first_sign:
                self.first_sign = -1
        band = SETTLING_FRACTION * self.peak if self.band is None else self.band
        if not a <= band:
            self.last_out = n

    def values(self, dt: float) -> Metrics:
        """The metrics of the rows so far (needs at least one row)."""
        band = self.spec.settling_band
        if band is None:
            band = SETTLING_FRACTION * self.peak
        first, other = (self.down, self.up) if self.first_sign < 0 else (self.up, self.down)
        return _results(
            self.i,
            self.n,
            dt,
            (self.peak, first, other),
            band,
            self.last_out,
            self.s_sum,
            self.changes,
            self.saturated,
        )
