"""The compiled calls that last as long as a session (a whole simulation, a whole
reference) release the GIL: the console's server runs them for previews beside the
heartbeats it forwards to running loops, and a loop stops the leg after 1 s without one.
Measured (a 600 s gait preview beside a 5 ms ticker thread): the ticker's worst gap was
972 ms with the GIL held, 14 ms released. The figure is a measurement, not asserted; the
option that gives it is."""

from __future__ import annotations

import pytest

from exocore.routines.reference_kernel import _fill
from exocore.simulator import _run_loop


@pytest.mark.parametrize("kernel", [_run_loop, _fill], ids=["simulation", "reference"])
def test_a_session_long_kernel_is_compiled_without_the_gil(kernel: object) -> None:
    assert kernel.targetoptions.get("nogil") is True  # type: ignore[attr-defined]
