"""The example law passes mcaframe's conformance kit, and its pull-off is the textbook one."""
from mcaframe.testing import check_law

from mcaframe_example_law import LINEAR_SOFTENING


def test_conforms():
    # law checks and two-element scene checks (one kernel compile, cached on disk)
    check_law(LINEAR_SOFTENING, values={"strength": "200 MPa", "critical_opening": "10 nm"})


def test_work_of_separation_by_hand():
    import numpy as np
    p = np.array([200e6, 10e-9])
    assert abs(LINEAR_SOFTENING.functions["potential"](10e-9, p) - 0.5 * 200e6 * 10e-9) < 1e-12
