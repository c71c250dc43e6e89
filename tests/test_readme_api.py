"""The README's "Python API" examples run as written (issue 18): each ```python block of that
section is executed in a fresh namespace; each ends in its own assertion on the physics
(volume kept by the offshore step, hydrostatic pressure read by the nearshore probe)."""
import pathlib
import re

import pytest

README = pathlib.Path(__file__).resolve().parent.parent / "README.md"


def api_examples():
    text = README.read_text()
    start = text.index("\n## Python API\n")
    end = text.index("\n## ", start + 5)
    return re.findall(r"```python\n(.*?)```", text[start:end], re.S)


def test_the_readme_has_an_offshore_and_a_nearshore_example():
    blocks = api_examples()
    assert len(blocks) == 2
    assert "ShallowWater" in blocks[0] and "EISPH" in blocks[1]


@pytest.mark.parametrize("k", [0, 1], ids=["offshore", "nearshore"])
def test_readme_python_api_example_runs(k):
    code = api_examples()[k]
    assert "assert " in code
    exec(compile(code, f"README.md Python API example {k + 1}", "exec"), {"__name__": "readme"})
