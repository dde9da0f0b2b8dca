"""Every public function of the C port's headers carries a CMSIS-DSP-style note.

As CMSIS-DSP's functions do, each one's doc block (``/** ... */`` right above it) has a
``@param`` line for every parameter, the Q format (or integer range) of every Q-typed one,
a ``@return`` unless it returns void, and a "Scaling and Overflow Behavior:" paragraph. The
headers are the firmware proper's and rig_link.h (the harness side a port may keep).
"""

import re
from pathlib import Path

import pytest

C_DIR = Path(__file__).resolve().parents[2] / "firmware_model" / "c"
HEADERS = (
    "q15.h",
    "smc_q15.h",
    "e2e_p2.h",
    "xcp_key.h",
    "xcp.h",
    "fw.h",
    "fw_node.h",
    "rig_link.h",
)
# A file-scope function declaration or inline definition: a type at column 0 (never
# typedef, a macro or an upper-case macro call), its name, its parameters.
FUNCTION = re.compile(
    r"^(?!typedef\b)((?:inline |extern )?(?:const )?[a-z_]\w*(?:\s*\*\s*|\s+))"  # type
    r"(\w+)\(([^)]*)\)\s*[;{]",  # name, parameters
    re.M,
)
Q_TYPES = ("q15_t", "q31_t", "q63_t")
# What a Q-typed parameter's note must name: its Q format, or its integer range.
Q_FORMAT = re.compile(r"\bQ\d+\b|\b\d\.\d+\b|\braw\b|\bint(?:16|32|64)_t\b|\d+\.\.\d+")
SCALING = "Scaling and Overflow Behavior:"
# "@param[in] a, b  description": the names, then the rest of the line.
PARAM = re.compile(r"@param(?:\[[^\]]*\])?\s+((?:\w+,\s*)*\w+)(.*)")


def public_functions(text: str) -> list[tuple[str, str, list[tuple[str, str]], str | None]]:
    """(return type, name, [(param type, param name)], doc block or None) per function."""
    found = []
    for m in FUNCTION.finditer(text):
        before = text[: m.start()].rstrip()
        doc = before[before.rfind("/**") :] if before.endswith("*/") else None
        params = []
        for p in m[3].split(","):
            p = re.sub(r"\[[^\]]*\]", "", p).strip()
            if p and p != "void":
                ptype, pname = p.rsplit(None, 1)
                params.append((ptype, pname.lstrip("*")))
        found.append((m[1].strip(), m[2], params, doc))
    return found


def problems(ret: str, params: list[tuple[str, str]], doc: str | None) -> list[str]:
    if doc is None:
        return ["no /** */ note"]
    out = []
    described = {}  # parameter name -> its @param line's description
    for m in PARAM.finditer(doc):
        for name in m[1].split(","):
            described[name.strip()] = m[2]
    for ptype, pname in params:
        if pname not in described:
            out.append(f"no @param for {pname}")
        elif ptype in Q_TYPES and not Q_FORMAT.search(described[pname]):
            out.append(f"@param {pname} ({ptype}) states no Q format or range")
    if not ret.endswith("void") and "@return" not in doc:
        out.append("no @return")
    tail = doc.split(SCALING, 1)[1] if SCALING in doc else ""
    if len(tail.strip(" */\n")) < 10:
        out.append(f"no '{SCALING}' paragraph")
    return out


@pytest.mark.parametrize("header", HEADERS)
def test_every_public_function_has_its_note(header: str) -> None:
    text = (C_DIR / header).read_text(encoding="utf-8")
    functions = public_functions(text)
    assert functions, header
    missing = {name: p for ret, name, params, doc in functions if (p := problems(ret, params, doc))}
    assert missing == {}


def test_the_check_catches_a_function_without_a_note() -> None:
    """The parser sees a bare prototype, a note without the scaling paragraph and an
    unnamed Q format, so the test above can fail."""
    text = (
        "/**\n * @brief x.\n * @param[in] a  Q15 value\n * @return Q15\n *\n"
        f" * {SCALING} saturates to int16_t.\n */\nq15_t good(q15_t a);\n\n"
        "/** @brief y. @param[in] a  a value @return sum */\nq15_t vague(q15_t a);\n\n"
        "void bare(fw_t *fw);\n"
    )
    got = {name: problems(ret, params, doc) for ret, name, params, doc in public_functions(text)}
    assert got == {
        "good": [],
        "vague": [
            "@param a (q15_t) states no Q format or range",
            f"no '{SCALING}' paragraph",
        ],
        "bare": ["no /** */ note"],
    }
