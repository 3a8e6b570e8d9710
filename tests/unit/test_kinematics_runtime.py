"""The run-time FK and Jacobian (pinocchio): equal to our numba DH kernels, safe from two threads at once, and a
URModel still pickles (into a spawned process too) without carrying pinocchio objects."""

from __future__ import annotations

import copy
import math
import multiprocessing
import pickle
import sys
import threading
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import pytest

from follow.frames import FloatArray
from follow.kinematics import MODELS, UR5, UR10e, URModel, fk_numba, jacobian_numba, warm_up


def _fresh(model: URModel) -> URModel:
    """An equal model whose pinocchio objects are not built yet."""
    return copy.copy(model)


@pytest.mark.parametrize("name", list(MODELS))
def test_pinocchio_fk_and_jacobian_equal_the_numba_kernels(name: str) -> None:
    model = MODELS[name]
    rng = np.random.default_rng(21)
    worst_T = worst_J = 0.0
    for q in rng.uniform(-2 * math.pi, 2 * math.pi, (500, 6)):
        T, J = model.fk(q), model.jacobian(q)
        worst_T = max(worst_T, float(np.max(np.abs(T - fk_numba(model, q)))))
        worst_J = max(worst_J, float(np.max(np.abs(J - jacobian_numba(model, q)))))
    assert worst_T < 1e-12
    assert worst_J < 1e-12


def test_return_types_are_fresh_c_contiguous_float64() -> None:
    q = np.array([0.3, -1.1, 1.4, -1.2, -1.5, 0.4])
    T, J = UR5.fk(q), UR5.jacobian(q)
    for arr, shape in ((T, (4, 4)), (J, (6, 6))):
        assert isinstance(arr, np.ndarray)
        assert arr.shape == shape and arr.dtype == np.float64
        assert arr.flags.c_contiguous and arr.flags.writeable
    T[0, 3] = 99.0  # the caller owns the result: the next call is not affected
    J[0, 0] = 99.0
    assert UR5.fk(q)[0, 3] == pytest.approx(fk_numba(UR5, q)[0, 3], abs=1e-12)
    assert UR5.jacobian(q)[0, 0] == pytest.approx(jacobian_numba(UR5, q)[0, 0], abs=1e-12)
    assert np.array_equal(T[3], [0.0, 0.0, 0.0, 1.0])


def test_accepts_lists_ints_and_strided_views_and_rejects_a_wrong_length() -> None:
    q = [0.3, -1.1, 1.4, -1.2, -1.5, 0.4]
    assert np.allclose(UR5.fk(q), fk_numba(UR5, np.array(q)), atol=1e-12)  # type: ignore[arg-type]
    assert np.allclose(UR5.fk(np.zeros(6, dtype=np.int64)), fk_numba(UR5, np.zeros(6)), atol=1e-12)
    strided = np.repeat(np.array(q), 2)[::2]  # a non-contiguous view of the same six values
    assert not strided.flags.c_contiguous
    assert np.allclose(UR5.jacobian(strided), jacobian_numba(UR5, np.array(q)), atol=1e-12)
    with pytest.raises(ValueError):
        UR5.fk(np.zeros(7))
    with pytest.raises(ValueError):
        UR5.jacobian(np.zeros(5))


def _two_threads_at_once(model: URModel, qs: list[FloatArray]) -> list[list[tuple[FloatArray, FloatArray]]]:
    """``(fk, jacobian)`` of every row of ``qs[k]`` computed by thread k, both threads started together."""
    results: list[list[tuple[FloatArray, FloatArray]]] = [[], []]
    errors: list[BaseException] = []
    start = threading.Barrier(2)

    def work(k: int) -> None:
        try:
            start.wait()
            results[k] = [(model.fk(q), model.jacobian(q)) for q in qs[k]]
        except BaseException as e:  # pragma: no cover - reported below
            errors.append(e)

    interval = sys.getswitchinterval()
    sys.setswitchinterval(1e-6)  # hand the GIL over as often as possible, so that the calls interleave
    try:
        threads = [threading.Thread(target=work, args=(k,)) for k in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    finally:
        sys.setswitchinterval(interval)
    assert not errors
    return results


def test_two_threads_calling_the_same_model_at_once_get_their_own_answers() -> None:
    model = _fresh(UR5)
    rng = np.random.default_rng(5)
    # rounds of 2 threads x 2000 configurations, until two calls were seen in flight at once (a second scratch Data
    # had to be made while the first was in use): the window is short, one round shows it about 9 times in 10
    for _ in range(10):
        qs = [rng.uniform(-math.pi, math.pi, (2000, 6)) for _ in range(2)]
        results = _two_threads_at_once(model, qs)
        for k in range(2):
            assert len(results[k]) == 2000
            for q, (T, J) in zip(qs[k], results[k], strict=True):
                assert np.max(np.abs(T - fk_numba(model, q))) < 1e-12
                assert np.max(np.abs(J - jacobian_numba(model, q))) < 1e-12
        if model._pinocchio().pool_size() >= 2:
            break
    else:
        pytest.fail("the two threads' calls never overlapped in 10 rounds: the test proved nothing")


@pytest.mark.parametrize("used", [False, True], ids=["before-use", "after-use"])
def test_a_pickled_model_carries_no_pinocchio_objects_and_works(used: bool) -> None:
    model = _fresh(UR10e.with_limits((-math.pi,) * 6, (math.pi,) * 6))
    q = np.array([0.2, -1.0, 1.1, -1.4, -1.6, 0.3])
    if used:
        model.fk(q)
        assert "_pin" in model.__dict__
    blob = pickle.dumps(model)
    assert b"pinocchio" not in blob
    back = pickle.loads(blob)
    assert back == model and back.q_max[0] == pytest.approx(math.pi)
    assert "_pin" not in back.__dict__  # rebuilt lazily, on first use
    assert np.allclose(back.fk(q), fk_numba(UR10e, q), atol=1e-12)
    assert np.allclose(back.jacobian(q), jacobian_numba(UR10e, q), atol=1e-12)
    clone = copy.deepcopy(back)
    assert clone._pinocchio() is not back._pinocchio()  # a copy never shares the scratch pool
    assert np.allclose(clone.fk(q), back.fk(q), atol=0.0)


def test_a_model_sent_to_a_spawned_process_computes_the_same_pose() -> None:
    q = np.array([0.3, -1.1, 1.4, -1.2, -1.5, 0.4])
    UR5.fk(q)  # built here: what travels must still be only the table
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        T = pool.submit(UR5.fk, q).result(timeout=120)
        J = pool.submit(UR5.jacobian, q).result(timeout=120)
    assert np.max(np.abs(T - fk_numba(UR5, q))) < 1e-12
    assert np.max(np.abs(J - jacobian_numba(UR5, q))) < 1e-12


def test_warm_up_builds_the_pinocchio_objects_of_the_models_given() -> None:
    model = _fresh(UR10e)
    assert "_pin" not in model.__dict__
    warm_up(model)
    assert "_pin" in model.__dict__


def test_a_copy_with_other_limits_shares_the_built_pinocchio_objects() -> None:
    model = _fresh(UR5)
    q = np.array([2.9, -1.0, 1.2, -1.5, -1.5, 0.4])
    unbuilt = model.with_limits((-1.0,) * 6, (1.0,) * 6)
    assert "_pin" not in unbuilt.__dict__  # nothing to share yet: it builds its own on first use
    model.fk(q)
    limited = model.with_limits((-1.0,) * 6, (1.0,) * 6)
    assert limited._pinocchio() is model._pinocchio()
    assert np.max(np.abs(limited.fk(q) - fk_numba(UR5, q))) < 1e-12  # FK ignores the limits (q[0] is outside)
    assert np.max(np.abs(limited.jacobian(q) - jacobian_numba(UR5, q))) < 1e-12
    assert limited.ik(limited.fk(q), q).shape == (0, 6)  # but IK respects them
    assert unbuilt._pinocchio() is not model._pinocchio()
