"""One conversion between map pixels and controller units (sourceseek.units): no module of the layers that handle
positions (hybrid, control, world, closedloop) writes its own."""

import re
from pathlib import Path

import sourceseek

SRC = Path(sourceseek.__file__).parent
# a literal 100 multiplied or divided by: 1 unit = 100 px written out instead of sourceseek.units
HUNDRED = re.compile(r"(?:[*/]\s*100(?:\.0*)?\b(?!\s*\.))|(?:\b100(?:\.0*)?\s*\*)")
LAYERS = ("hybrid", "control", "world", "closedloop")
NOT_UNITS = {  # a factor of 100 that is no unit conversion: module -> why
    "world/complexity.py": "8-bit brightness levels / 100 in the complexity score",
}


def test_no_second_pixel_unit_conversion():
    hits = []
    for path in sorted(p for layer in LAYERS for p in (SRC / layer).rglob("*.py")):
        rel = path.relative_to(SRC).as_posix()
        if rel in NOT_UNITS:
            continue
        for n, line in enumerate(path.read_text().splitlines(), 1):
            code = line.split("#", 1)[0]
            if HUNDRED.search(code):
                hits.append(f"{rel}:{n}: {line.strip()}")
    assert not hits, "convert px <-> units with sourceseek.units (PX_PER_UNIT, px_to_units, units_to_px):\n" + \
        "\n".join(hits)
