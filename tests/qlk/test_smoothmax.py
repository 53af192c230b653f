import numpy as np
import pytest

from qlk.smoothmax import SmoothMax, smooth_max, smooth_max_weights
from tests.qlk.helpers import central_diff, max_rel_error


def test_lse_matches_naive_and_is_stable():
    rng = np.random.default_rng(0)
    q = rng.normal(size=(5, 4))
    sm = SmoothMax("lse", temperature=0.7)
    naive = 0.7 * np.log(np.exp(q / 0.7).sum(axis=1))
    np.testing.assert_allclose(smooth_max(q, sm), naive, rtol=1e-13)
    big = q + 1e4
    np.testing.assert_allclose(smooth_max(big, sm), naive + 1e4, rtol=1e-13)
    w = smooth_max_weights(big, sm)
    np.testing.assert_allclose(w.sum(axis=1), 1.0)
    assert np.all(np.isfinite(w))


def test_pnorm_matches_naive_and_bounds():
    rng = np.random.default_rng(1)
    q = rng.uniform(0.5, 2.0, size=(5, 3))
    sm = SmoothMax("pnorm", kappa=7.0)
    naive = (q**7).sum(axis=1) ** (1 / 7)
    np.testing.assert_allclose(smooth_max(q, sm), naive, rtol=1e-13)
    v = smooth_max(q, SmoothMax("pnorm", kappa=100.0))
    assert np.all(v >= q.max(axis=1)) and np.all(v <= 3**0.01 * q.max(axis=1) * (1 + 1e-12))
    # huge values: no overflow thanks to the factored-out max
    v_big = smooth_max(q * 1e300, SmoothMax("pnorm", kappa=100.0))
    assert np.all(np.isfinite(v_big))


@pytest.mark.parametrize("sm", [SmoothMax("lse", temperature=0.5), SmoothMax("pnorm", kappa=5.0)])
def test_weights_are_the_gradient(sm):
    rng = np.random.default_rng(2)
    q = rng.uniform(0.5, 2.0, size=(4, 3))
    w = smooth_max_weights(q, sm)
    for s in range(4):
        num = central_diff(lambda x, s=s: smooth_max(x[None, :], sm)[0], q[s].copy())
        assert max_rel_error(w[s], num) < 1e-8


def test_active_mask_skips_rows():
    q = np.array([[1.0, 2.0], [0.0, 0.0], [-1.0, 3.0]])
    sm = SmoothMax("pnorm", kappa=3.0)
    active = np.array([True, False, True])
    with pytest.raises(ValueError, match="p-norm smooth max needs positive Q; Q\\[2\\]"):
        smooth_max(q, sm, active=active)
    active = np.array([True, False, False])
    v = smooth_max(q, sm, active=active)
    assert v[1] == 0.0 and v[2] == 0.0 and v[0] > 2.0
    assert np.all(smooth_max_weights(q, sm, active=active)[1:] == 0.0)


def test_resolve_and_validation():
    sm = SmoothMax().resolve(4.0)
    assert sm.temperature == 0.25
    assert SmoothMax(temperature=2.0).resolve(4.0).temperature == 2.0
    assert SmoothMax("pnorm").resolve(3.0) == SmoothMax("pnorm")
    with pytest.raises(ValueError, match="temperature: unresolved"):
        smooth_max(np.zeros((2, 2)), SmoothMax())
    with pytest.raises(ValueError, match="kind"):
        SmoothMax("max")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="temperature"):
        SmoothMax(temperature=-1.0)
    with pytest.raises(ValueError, match="kappa"):
        SmoothMax("pnorm", kappa=0.5)
    with pytest.raises(ValueError, match="rationality"):
        SmoothMax().resolve(0.0)
    with pytest.raises(ValueError, match="q: expected shape"):
        smooth_max(np.zeros(3), SmoothMax(temperature=1.0))


def test_contraction_check():
    SmoothMax("lse").check_contraction(0.99, 100)
    SmoothMax("pnorm", kappa=100.0).check_contraction(0.9, 5)
    with pytest.raises(ValueError, match=r"does not contract: gamma \* \|A\|\*\*\(1/kappa\)"):
        SmoothMax("pnorm", kappa=2.0).check_contraction(0.9, 5)
    with pytest.raises(ValueError, match="does not contract"):
        SmoothMax("pnorm", kappa=100.0).check_contraction(0.99, 3)
