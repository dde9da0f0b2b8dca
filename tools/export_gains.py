"""Write the C initialiser of ``smc_q15_t`` for one controller parameter set.

Usage::

    python tools/export_gains.py --out firmware_model/c/smc_gains_paper.h
    python tools/export_gains.py --phi 0.05 --out firmware_model/c/smc_gains_bl.h

The coefficients are computed by `firmware_model.smc_q15.smc_init_q15` (the
only place floats meet the fixed-point gains); the header carries a comment
block with the float parameters and the gains the Q15 step realises, and one
macro, named after the file (``smc_gains_paper.h`` -> ``SMC_GAINS_PAPER``),
that expands to a designated initialiser::

    static smc_q15_t smc = SMC_GAINS_PAPER;

The output is a pure function of the parameters (no date, no path), so a
fresh generation is byte-identical to a committed header. Without ``--out``
the header goes to stdout. Bad parameters print one line on stderr and exit 2.
"""

import argparse
import re
import sys
from pathlib import Path

try:
    import rig  # noqa: F401  (installed, or run from the repo root with -m)
except ImportError:  # run as a script from a checkout: put the repo root on the path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from firmware_model import formats
from firmware_model.params import SmcParams
from firmware_model.smc_q15 import SmcLinkQ15, SmcQ15, smc_init_q15
from rig.cli import CliError, Parser, add_param_args, run_main, smc_params_from_args

PROG = "tools/export_gains.py"
DEFAULT_NAME = "smc_gains"

# smc_link_q15_t fields in declaration order, with their C literal suffix ("" signed, "u").
LINK_FIELDS = (
    ("thd_fract", ""),
    ("thd_rshift", "u"),
    ("ph_fract", ""),
    ("ph_rshift", "u"),
    ("zeta_fract", ""),
    ("zeta_lshift", "u"),
    ("zeta_rshift", "u"),
    ("k_sw", ""),
    ("u_lim", ""),
    ("bl_fract", ""),
    ("bl_rshift", "u"),
)


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, help="header to write (default: stdout)")
    p.add_argument(
        "--name",
        help="file stem for the include guard and macro (default: --out's stem, or smc_gains)",
    )
    add_param_args(p)
    return p


def _ident(stem: str) -> str:
    """C identifier in upper case from a file stem: smc_gains_paper -> SMC_GAINS_PAPER."""
    name = re.sub(r"[^0-9A-Za-z_]", "_", stem).upper()
    return name if not name[:1].isdigit() else "_" + name


def _rel(realised: float, target: float) -> str:
    if target == 0.0:
        return "exact" if realised == 0.0 else "target 0"
    return f"rel. error {(realised - target) / target:+.2e}"


def _link_gains(p: SmcParams, c: SmcLinkQ15, j_eq: float) -> list[str]:
    """Comment lines: each float gain, the Q15 coefficient and what the step applies."""
    c_thd = p.b_eq - j_eq * p.zeta
    thd_gain = c.thd_fract * 2.0**-c.thd_rshift * formats.U_FS_NM / formats.THD_FS_RAD_S
    ph_gain = c.ph_fract * 2.0**-c.ph_rshift * formats.U_FS_NM / formats.PH_FS_RAD
    zeta_shift = c.zeta_lshift - c.zeta_rshift
    zeta_gain = c.zeta_fract * 2.0 ** (zeta_shift - 15) * formats.THD_FS_RAD_S / formats.TH_FS_RAD
    k_sw = c.k_sw * formats.U_LSB_NM
    u_max = c.u_lim * formats.U_LSB_NM
    lines = [
        f"c_thd = b - Je zeta = {c_thd:.9g} N m s/rad: thd_fract {c.thd_fract} >> "
        f"{c.thd_rshift} -> {thd_gain:.9g} ({_rel(thd_gain, c_thd)})",
        f"k                   = {p.k_stiff:.9g} N m/rad: ph_fract {c.ph_fract} >> "
        f"{c.ph_rshift} -> {ph_gain:.9g} ({_rel(ph_gain, p.k_stiff)})",
        f"zeta                = {p.zeta:.9g} 1/s: zeta_fract {c.zeta_fract} * 2**"
        f"{c.zeta_lshift} >> {c.zeta_rshift} -> {zeta_gain:.9g} ({_rel(zeta_gain, p.zeta)})",
        f"K                   = {p.k_sw:.9g} N m: k_sw {c.k_sw} LSB -> {k_sw:.9g} "
        f"({_rel(k_sw, p.k_sw)})",
        f"u_max               = {p.u_max:.9g} N m: u_lim {c.u_lim} LSB -> {u_max:.9g} "
        f"({_rel(u_max, p.u_max)})",
    ]
    if p.phi is not None:
        bl_gain = c.bl_fract * 2.0**-c.bl_rshift
        phi = formats.THD_FS_RAD_S / (32768.0 * bl_gain)
        lines.append(
            f"phi                 = {p.phi:.9g} rad/s: bl_fract {c.bl_fract} >> "
            f"{c.bl_rshift} -> {phi:.9g} ({_rel(phi, p.phi)})"
        )
    return lines


def _command(p: SmcParams, file_name: str) -> str:
    d = SmcParams()
    args = ["python", PROG]
    for opt, value, default in (
        ("--zeta", p.zeta, d.zeta),
        ("--k-sw", p.k_sw, d.k_sw),
        ("--u-max", p.u_max, d.u_max),
        ("--phi", p.phi, d.phi),
    ):
        if value != default:
            args += [opt, repr(value)]
    return " ".join([*args, "--out", file_name])


def _initialiser(name: str, link: SmcLinkQ15) -> list[str]:
    """Macro lines of one link's designated initialiser, one field a line."""
    lines = [f"        .{name} = {{ \\"]
    for field, suffix in LINK_FIELDS:
        lines.append(f"            .{field} = {getattr(link, field)}{suffix}, \\")
    lines.append("        }, \\")
    return lines


def render_header(p: SmcParams, stem: str) -> str:
    """The header text for parameters ``p`` (validated by smc_init_q15) and file stem ``stem``."""
    s: SmcQ15 = smc_init_q15(p)
    ident = _ident(stem)
    file_name = f"{stem}.h"
    phi = "off (sgn(S))" if p.phi is None else f"{p.phi!r} rad/s (boundary layer sat(S/phi))"
    out = [
        "/**",
        f" * @file {file_name}",
        " * @brief smc_q15_t initialiser for one parameter set. Generated: do not edit.",
        " *",
        f" * Generated by: {_command(p, file_name)}",
        " * from firmware_model.smc_q15.smc_init_q15 (offline, floats); the firmware",
        " * itself never sees a float.",
        " *",
        " * Parameters (SI, firmware_model.params.SmcParams):",
        f" *   zeta    = {p.zeta!r} 1/s",
        f" *   k_sw    = {p.k_sw!r} N m",
        f" *   b_eq    = {p.b_eq!r} N m s/rad",
        f" *   k_stiff = {p.k_stiff!r} N m/rad",
        f" *   j_eq    = {p.j_eq[0]!r}, {p.j_eq[1]!r} kg m^2 (links 1, 2)",
        f" *   u_max   = {p.u_max!r} N m",
        f" *   phi     = {phi}",
        " *",
        " * Full scales (firmware_model.formats): "
        f"TH_FS {formats.TH_FS_RAD:g} rad, THD_FS {formats.THD_FS_RAD_S:g} rad/s,",
        f" * PH_FS {formats.PH_FS_RAD:g} rad, U_FS {formats.U_FS_NM:g} N m.",
        " *",
        " * Realised gains (float gain: Q15 coefficient -> what the step applies):",
    ]
    for n, (link, j_eq) in enumerate(((s.link1, p.j_eq[0]), (s.link2, p.j_eq[1])), start=1):
        out.append(f" *   link {n}:")
        out += [f" *     {line}" for line in _link_gains(p, link, j_eq)]
    out += [
        " */",
        f"#ifndef {ident}_H",
        f"#define {ident}_H",
        "",
        "#include <stdbool.h>",
        "",
        '#include "smc_q15.h"',
        "",
        f"/* Usage: static smc_q15_t smc = {ident}; (run state starts reset) */",
        f"#define {ident} \\",
        "    { \\",
        *_initialiser("link1", s.link1),
        *_initialiser("link2", s.link2),
        f"        .boundary = {'true' if s.boundary else 'false'}, \\",
        "        .ticks = 0u, \\",
        "        .sat_count = 0u, \\",
        "    }",
        "",
        f"#endif /* {ident}_H */",
        "",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    p = smc_params_from_args(args)
    stem = args.name or (args.out.stem if args.out is not None else DEFAULT_NAME)
    if not re.fullmatch(r"[A-Za-z_][0-9A-Za-z_]*", stem):
        raise CliError(f"file stem {stem!r} is not a C identifier; pass --name")
    text = render_header(p, stem)
    if args.out is None:
        sys.stdout.write(text)
        return 0
    try:
        args.out.write_text(text, encoding="ascii", newline="\n")
    except OSError as e:
        raise CliError(f"--out {args.out}: {e.strerror or e}") from None
    return 0


if __name__ == "__main__":
    sys.exit(run_main(PROG, main, None))
