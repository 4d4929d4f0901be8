"""The launch files, checked as far as possible without the `launch` package (not in the
wheels): they parse, every executable they start is a console script of this package (or the
`vbi` command), and every config or launch file they reference exists. Where `launch` and
`launch_ros` are importable (a ROS machine), their descriptions are also built."""
import ast
import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
LAUNCH = sorted((REPO / "launch").glob("*.launch.py"))


def console_scripts():
    text = (REPO / "setup.py").read_text()
    return set(re.findall(r'"(\w+) = vbi_ros\.[\w.]+:main"', text))


def test_the_three_launch_files_exist():
    assert {p.name for p in LAUNCH} == {"rig.launch.py", "sim.launch.py", "replay.launch.py"}


@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_launch_file_references_only_existing_executables_and_files(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    scripts = console_scripts()
    executables, joined = [], []
    # helpers defined in the file that take an `executable` argument (e.g. managed(...))
    helpers = {f.name: [a.arg for a in f.args.args].index("executable") for f in ast.walk(tree)
               if isinstance(f, ast.FunctionDef) and "executable" in [a.arg for a in f.args.args]}
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, "id", None) in helpers:
            arg = node.args[helpers[node.func.id]]
            assert isinstance(arg, ast.Constant), f"{path.name}: executable must be a literal"
            executables.append(arg.value)
        if isinstance(node, ast.keyword) and node.arg == "executable":
            if isinstance(node.value, ast.Name) and node.value.id == "executable":
                continue  # inside such a helper: its call sites are checked above
            assert isinstance(node.value, ast.Constant), f"{path.name}: executable must be a literal"
            executables.append(node.value.value)
        if isinstance(node, ast.keyword) and node.arg == "package":
            assert node.value.value == "vbi_ros"
        if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "join":
            parts = [a.value for a in node.args if isinstance(a, ast.Constant)]
            if parts:
                joined.append(parts)
        if isinstance(node, ast.keyword) and node.arg == "cmd" and isinstance(node.value, ast.List):
            first = node.value.elts[0]
            assert isinstance(first, ast.Constant) and first.value in scripts | {"vbi"}
    for exe in executables:
        assert exe in scripts, f"{path.name}: '{exe}' is not a console script in setup.py"
    for parts in joined:
        if parts[-1].endswith((".yaml", ".py")):
            sub = "launch" if parts[-1].endswith(".py") else "config"
            rel = Path(*parts) if parts[0] in ("launch", "config") else Path(sub, *parts)
            assert (REPO / rel).exists(), f"{path.name}: references {rel}, which does not exist"
    # the generate function is there
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)


@pytest.mark.skipif(importlib.util.find_spec("launch_ros") is None,
                    reason="launch/launch_ros are not in the pip wheels: only checked statically here")
@pytest.mark.parametrize("path", LAUNCH, ids=lambda p: p.name)
def test_launch_description_builds(path):
    spec = importlib.util.spec_from_file_location(path.stem.replace(".", "_"), path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.generate_launch_description().entities
