"""The runnable example of docs/python.md runs (the Maya/Houdini ones are shown, not run)."""

import re

from conftest import ROOT


def test_the_numpy_example_of_docs_python_md_runs(capsys):
    text = (ROOT / "docs" / "python.md").read_text()
    section = text.split("## A fit on numpy arrays (runnable)", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    exec(compile(code, "docs/python.md", "exec"), {})
    assert "<skinfit.Fit bones=2" in capsys.readouterr().out
