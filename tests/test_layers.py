"""The tree's layers, checked: which package may import what.

- ``companion.core`` and ``companion.planner`` are pure: no pymavlink, asyncio, socket, wall
  clock (``time``), threads of I/O, nor any companion layer above them.
- Only ``companion.mavlink.codec`` imports pymavlink.
- ``companion.mavlink`` is sans-I/O (no asyncio, socket, ``time``), codec included.
- Only ``companion.sim`` imports ``sim_vehicle``.

Every import counts, including those inside functions, so a lazy import cannot hide a breach.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "companion"

PURE = ("companion.core", "companion.planner")
IO_MODULES = ("pymavlink", "asyncio", "socket", "time", "selectors", "subprocess", "sim_vehicle")
ABOVE_CORE = ("companion.mavlink", "companion.runtime", "companion.cli", "companion.sim")


def _module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), filename=str(path))
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.add(node.module)
            out.update(f"{node.module}.{a.name}" for a in node.names)
    return out


MODULES = {_module_name(p): _imports(p) for p in sorted(PKG.rglob("*.py"))}


def _within(name: str, prefixes: tuple[str, ...]) -> bool:
    return any(name == p or name.startswith(p + ".") for p in prefixes)


def test_the_layers_exist() -> None:
    for layer in ("core", "planner", "mavlink", "runtime", "cli", "sim"):
        assert (PKG / layer / "__init__.py").is_file(), layer
    assert len([m for m in MODULES if _within(m, PURE)]) >= 10


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _within(m, PURE)))
def test_the_pure_core_does_no_io(module: str) -> None:
    bad = sorted(i for i in MODULES[module] if _within(i, IO_MODULES) or _within(i, ABOVE_CORE))
    assert not bad, f"{module} imports {bad}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _within(m, ("companion.mavlink",))))
def test_the_wire_layer_is_sans_io(module: str) -> None:
    bad = sorted(i for i in MODULES[module]
                 if _within(i, ("asyncio", "socket", "time", "selectors", "sim_vehicle"))
                 or _within(i, ("companion.runtime", "companion.cli", "companion.sim")))
    assert not bad, f"{module} imports {bad}"


def test_only_the_codec_imports_pymavlink() -> None:
    importers = sorted(m for m, imps in MODULES.items() if any(_within(i, ("pymavlink",)) for i in imps))
    assert importers == ["companion.mavlink.codec"]


def test_only_the_sim_layer_imports_sim_vehicle() -> None:
    importers = sorted(m for m, imps in MODULES.items() if any(_within(i, ("sim_vehicle",)) for i in imps))
    assert all(_within(m, ("companion.sim",)) for m in importers), importers


#: The wire vocabulary users: they take dataclasses and constants from companion.mavlink.messages,
#: never from the codec, so that they do not pull in pymavlink.
WIRE_VOCABULARY_USERS = ("companion.mavlink.mission_protocol", "companion.mavlink.vehicle_state",
                         "companion.mavlink.traffic_reports")


@pytest.mark.parametrize("module", WIRE_VOCABULARY_USERS)
def test_protocol_modules_use_messages_not_the_codec(module: str) -> None:
    assert module in MODULES, module
    bad = sorted(i for i in MODULES[module] if _within(i, ("companion.mavlink.codec", "pymavlink")))
    assert not bad, f"{module} imports {bad}: take the names from companion.mavlink.messages"


def test_messages_and_the_protocol_modules_load_without_pymavlink() -> None:
    import subprocess
    import sys

    code = ("import sys\n"
            + "".join(f"import {m}\n" for m in ("companion.mavlink.messages",) + WIRE_VOCABULARY_USERS)
            + "loaded = sorted(m for m in sys.modules if m.split('.')[0] == 'pymavlink')\n"
            "assert not loaded, loaded\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
