"""docs/api.md's examples run as doctests, on the emulator and the model, in a temporary folder."""

import doctest
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def test_api_md_examples(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = doctest.testfile(str(DOC), module_relative=False, optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                              raise_on_error=False, verbose=False, report=True)
    assert result.attempted >= 20, result
    assert result.failed == 0, f"{result.failed} of {result.attempted} examples of {DOC.name} failed (see the output above)"
