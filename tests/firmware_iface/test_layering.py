"""What crosses the wire does not depend on who plays the vehicle: no module of firmware_iface
imports sim (the sim's ArduPilot emulator is built on firmware_iface, not the other way), and
the MAVLink backend opened by link string is the companion's end."""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_iface import LinkError, open_link

REPO = Path(__file__).resolve().parents[2]


def _imported_roots(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out |= {a.name.split(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.add(node.module.split(".")[0])
        elif isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "import_module" and node.args \
                and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            out.add(node.args[0].value.split(".")[0])
    return out


def test_no_firmware_iface_module_imports_sim():
    files = sorted((REPO / "firmware_iface").rglob("*.py"))
    assert len(files) > 8
    bad = [str(f.relative_to(REPO)) for f in files if "sim" in _imported_roots(f)]
    assert bad == []


def test_opening_every_backend_loads_no_sim_module():
    code = ("import sys, json\n"
            "import firmware_iface.mavlink.companion, firmware_iface.can_link\n"
            "print(json.dumps(sorted(m for m in sys.modules if m == 'sim' or m.startswith('sim.'))))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout.strip().splitlines()[-1]) == []


def test_the_mavlink_vehicle_end_is_not_opened_by_link_string():
    with pytest.raises(LinkError, match=r"udpin:127\.0\.0\.1:9: the MAVLink backend is the companion side only.*"
                                        r"sim\.autopilot\.open_vehicle_link"):
        open_link("udpin:127.0.0.1:9", "vehicle")
