"""design.placement.single_threaded: BLAS on one thread inside, the old setting restored after."""

import numpy as np
import pytest
import scipy.linalg

from bblab import model
from bblab.design.placement import place, single_threaded

threadpoolctl = pytest.importorskip("threadpoolctl")


def _blas_threads():
    return [i["num_threads"] for i in threadpoolctl.threadpool_info() if i["user_api"] == "blas"]


def test_one_thread_inside_and_restored_after():
    scipy.linalg.expm(np.eye(2))  # scipy's BLAS loaded
    before = _blas_threads()
    with single_threaded():
        assert set(_blas_threads()) == {1}
        with single_threaded():  # nested
            assert set(_blas_threads()) == {1}
        assert set(_blas_threads()) == {1}
    assert _blas_threads() == before


def test_as_a_decorator_and_results_unchanged():
    seen = []

    @single_threaded()
    def work(M):
        seen.append(set(_blas_threads()))
        return scipy.linalg.expm(M)

    M = np.zeros((5, 5))
    s = model.linear()
    M[:4, :4], M[:4, 4] = s.A * 0.01, s.B[:, 0] * 0.01
    np.testing.assert_array_equal(work(M), scipy.linalg.expm(M))
    assert seen == [{1}]
    d = place(s, [-6 + 6j, -6 - 6j, -20, -60])  # place runs single-threaded itself
    assert [round(float(k), 4) for k in d.K] == [13.9274, 3.2497, 0.6386, -0.0069]


def test_an_exception_restores_the_threads():
    before = _blas_threads()
    with pytest.raises(ZeroDivisionError), single_threaded():
        raise ZeroDivisionError
    assert _blas_threads() == before
