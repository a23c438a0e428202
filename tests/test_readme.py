"""The README's commands are the ones CI runs."""

from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_test_command_is_what_ci_runs() -> None:
    readme_lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    block = readme_lines[readme_lines.index("```") + 1 : readme_lines.index("```") + 3]
    ci_commands = [
        line
        for line in (ROOT / ".ci" / "run").read_text(encoding="utf-8").splitlines()
        if line.startswith("python3 -m venv")
    ]
    assert len(block) == 2
    assert "showc compile shows/" in block[0]
    assert ci_commands == [block[1]]
