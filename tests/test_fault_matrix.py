"""docs/faults.md is the rendering of the fault rows that the tests run
(tests/fault_matrix.py), and every row's exit code is one of eascal's."""

import re
from pathlib import Path

import fault_matrix

from eascal.cli import exit_codes

ROOT = Path(__file__).resolve().parents[1]


def test_docs_faults_is_the_rendering_of_the_test_rows():
    text = (ROOT / "docs" / "faults.md").read_text()
    assert text == fault_matrix.render(), (
        "docs/faults.md is out of date: .venv/bin/python tests/fault_matrix.py > docs/faults.md")


def test_every_row_exits_with_a_code_of_eascal():
    codes = {v for k, v in vars(exit_codes).items() if k.startswith("EXIT_")}
    rows = list(fault_matrix.rows())
    assert len(rows) > 100
    for title, command, code, fragment in rows:
        assert code in codes, (command, code)
        assert fragment.strip(), command                 # every row checks a message
    for _, code, fragment, _ in fault_matrix.INJECTED:
        assert code in codes and fragment.strip()


def test_every_injected_fault_names_a_test_that_exists():
    for *_, test in fault_matrix.INJECTED:
        file, name = test.split("::")
        source = (ROOT / "tests" / file).read_text()
        assert re.search(rf"^def {name}\(", source, re.M), test
