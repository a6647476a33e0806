"""The README's Python example runs and prints what its comments say."""

import contextlib
import io
import re
from pathlib import Path


def test_readme_python_example_runs():
    readme = (Path(__file__).parents[1] / "README.md").read_text()
    block = re.search(r"```python\n(.*?)```", readme, re.S).group(1)
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(block, "README.md", "exec"), {})
    lines = printed.getvalue().splitlines()
    assert lines[0].startswith("0.217")
    assert "x0=600, y0=300, x1=650, y1=340" in lines[1]
