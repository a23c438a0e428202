"""ArduPilot parameter files (`OUT/ardupilot.parm`): the vehicle settings a show assumes.

The format is ArduPilot's defaults file (what `--defaults` and MAVProxy's `param load` read):
one `NAME VALUE` per line (a comma or tabs may separate them), `#` starts a comment, blank
lines are ignored. Names are ArduPilot's: up to 16 characters of A-Z, 0-9 and `_`, starting
with a letter. Values are finite numbers. A name given twice is an error (which one would
the vehicle keep?). The reader is bounded: at most MAX_PARAMETERS lines that set something,
MAX_FILE_BYTES in all.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

from showc.compiled.mission import read_input_text
from showc.errors import InputError, Problem

PARAM_FILE_NAME = "ardupilot.parm"
MAX_PARAMETERS = 2000  # ArduCopter 4.7 has about 1,400
MAX_FILE_BYTES = 1 << 20
MAX_NAME_LENGTH = 16  # PARAM_SET.param_id is char[16]
_NAME = re.compile(r"^[A-Z][A-Z0-9_]*$")


@dataclass(frozen=True)
class Parameter:
    """One `NAME VALUE` line of a parameter file (`line` is 1-based, for messages)."""

    name: str
    value: float
    line: int


def parse_param_file(text: str, file: Path | str) -> tuple[Parameter, ...]:
    """The parameters of a defaults-file text; an InputError names the file and line."""
    if len(text.encode("utf-8")) > MAX_FILE_BYTES:
        raise InputError(file, [Problem("", f"larger than {MAX_FILE_BYTES} bytes")])
    out: list[Parameter] = []
    seen: dict[str, int] = {}
    for number, raw in enumerate(text.splitlines(), start=1):
        row = raw.split("#", 1)[0].strip()
        if not row:
            continue
        cells = row.replace(",", " ").split()
        if len(cells) != 2:
            raise InputError(
                file, [Problem("", f"expected 'NAME VALUE', got '{row[:60]}'", number)]
            )
        name, text_value = cells
        if len(name) > MAX_NAME_LENGTH or not _NAME.match(name):
            raise InputError(
                file,
                [
                    Problem(
                        "",
                        f"'{name[:40]}' is not a parameter name (A-Z, 0-9, _, at most "
                        f"{MAX_NAME_LENGTH} characters)",
                        number,
                    )
                ],
            )
        try:
            value = float(text_value)
        except ValueError:
            raise InputError(
                file, [Problem(name, f"'{text_value[:40]}' is not a number", number)]
            ) from None
        if not math.isfinite(value) or abs(value) > 3.4e38:
            raise InputError(file, [Problem(name, f"{text_value} is not a finite float", number)])
        if name in seen:
            raise InputError(
                file, [Problem(name, f"set again (first on line {seen[name]})", number)]
            )
        if len(out) >= MAX_PARAMETERS:
            raise InputError(file, [Problem("", f"more than {MAX_PARAMETERS} parameters", number)])
        seen[name] = number
        out.append(Parameter(name, value, number))
    return tuple(out)


def read_param_file(path: Path | str) -> tuple[Parameter, ...]:
    """`parse_param_file` of a file (read as UTF-8; an unreadable file is an InputError)."""
    file = Path(path)
    return parse_param_file(read_input_text(file, MAX_FILE_BYTES), file)
