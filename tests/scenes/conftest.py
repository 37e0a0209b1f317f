"""Scene tests run the MCA kernels on one Numba thread: the scenes are small (< 2000 automata)
and on the shared 2-core machine a second thread only adds fork-join waits."""

import numba
import pytest


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(before)
