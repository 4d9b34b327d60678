"""The house rules hold: the package's layers (docs/conventions.md; import-linter's contract in pyproject.toml) and
ruff's lint (pyproject.toml's rules, the complexity limit among them), and the functions' length."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_no_module_imports_a_module_of_a_higher_layer(capsys):
    from importlinter.cli import lint_imports

    code = lint_imports(config_filename=str(ROOT / "pyproject.toml"), no_cache=True, no_logo=True)
    assert code == 0, capsys.readouterr().out  # the broken contract's report names the importing module and the path


def test_ruff_finds_nothing_to_lint_or_to_format():
    import subprocess
    import sys

    for command in (["check"], ["format", "--check"]):  # the lint, and the one format
        result = subprocess.run(
            [sys.executable, "-m", "ruff", *command, "--no-cache", "src", "tests", "benchmarks"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
        )
        assert result.returncode == 0, result.stdout + result.stderr


#: docs/conventions.md (Style): a function past this many lines, its docstring included, splits along its seams
MAX_FUNCTION_LINES = 80


def test_no_function_in_the_package_runs_past_80_lines():
    import ast

    long = []
    for path in sorted((ROOT / "src" / "drogue").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and node.end_lineno - node.lineno + 1 > MAX_FUNCTION_LINES:
                long.append(f"{path.relative_to(ROOT)}:{node.lineno} {node.name} ({node.end_lineno - node.lineno + 1} lines)")
    assert not long, "\n".join(long)
