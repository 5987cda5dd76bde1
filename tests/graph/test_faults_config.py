"""Every bad start-up configuration ends the command with one ERROR line, never a traceback."""

import pytest
from fault_injection import load

faults = load()
CASES = list(faults.CONFIG_CASE_NAMES)


@pytest.mark.graph
@pytest.mark.parametrize("case", CASES)
def test_a_bad_configuration_is_one_error_line_and_a_non_zero_exit(ros, procs, case):
    result = faults.config(ros, procs, cases=[case])
    assert result.tried == 1
    detail = result.details[case]
    assert result.survived == 1, (detail, result.notes)
