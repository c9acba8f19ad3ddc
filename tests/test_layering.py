"""The layering rules of idmbench/__init__.py, checked on the source (imports only)."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _files(pkg: str):
    return sorted((ROOT / pkg).rglob("*.py"))


PURE_ALLOWED = ("numpy", "numba", "scipy", "idmbench.model", "idmbench.protocol")


def test_protocol_and_model_are_pure():
    stdlib_io = {"socket", "serial", "can", "subprocess", "select", "click", "rich", "matplotlib", "os", "time"}
    for pkg in ("idmbench/protocol", "idmbench/model"):
        for f in _files(pkg):
            for name in _imports(f):
                top = name.split(".")[0]
                assert top not in stdlib_io, f"{f.relative_to(ROOT)} imports {name}"
                if top == "idmbench":
                    assert name.startswith(PURE_ALLOWED), f"{f.relative_to(ROOT)} imports {name}"


def test_idmbench_never_imports_firmware_sim():
    for f in _files("idmbench"):
        assert not any(n.split(".")[0] == "firmware_sim" for n in _imports(f)), f


def test_firmware_sim_uses_only_protocol_model_and_control():
    for f in _files("firmware_sim"):
        for name in _imports(f):
            if name.split(".")[0] == "idmbench":
                assert name.startswith(("idmbench.model", "idmbench.protocol", "idmbench.control")), \
                    f"{f.relative_to(ROOT)} imports {name}"


def test_control_is_pure_code_a_dsp_could_run():
    # the closed-loop controller runs inside the emulator: numpy, the standard library, model, protocol
    for f in _files("idmbench/control"):
        for name in _imports(f):
            top = name.split(".")[0]
            assert top not in {"socket", "serial", "can", "subprocess", "select", "click", "rich", "matplotlib",
                               "scipy", "time", "os"}, f"{f.relative_to(ROOT)} imports {name}"
            if top == "idmbench":
                assert name.startswith(("idmbench.control", "idmbench.model", "idmbench.protocol")), \
                    f"{f.relative_to(ROOT)} imports {name}"


def test_only_the_cli_imports_rich():
    for f in _files("idmbench"):
        if "cli" in f.parts:
            continue
        assert not any(n.split(".")[0] == "rich" for n in _imports(f)), f
