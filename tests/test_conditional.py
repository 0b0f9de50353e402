"""Closed-form conditioning of a Gaussian mixture (``priors.conditional``) against the
joint density divided by the marginal."""
import numpy as np
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from priors.conditional import ConditionalGaussians


def _mixture(rng, k=4, dx=2, du=3):
    a = rng.normal(size=(k, dx + du, dx + du))
    cov = a @ np.swapaxes(a, -1, -2) + 0.3 * np.eye(dx + du)
    return rng.dirichlet(np.ones(k)), rng.normal(size=(k, dx + du)), cov


def test_conditional_is_the_joint_over_the_marginal_at_every_width():
    rng = np.random.default_rng(0)
    weights, means, cov = _mixture(rng)
    dx = 2
    cond = ConditionalGaussians(weights, means[:, dx:], cov, dx)
    x, u = rng.normal(size=(50, dx)), rng.normal(size=(50, 3))
    l = x[None] - means[:, None, :dx]                                    # (K, N, Dx)
    for f in (1.0, 2.5, 16.0):
        # the conditional of the mixture whose every C_k is scaled by f: scale the joint's
        # u block so that S_uu - S_ux S_xx^-1 S_xu is multiplied by f, gains kept
        joint = []
        for k in range(len(weights)):
            sxx, sxu = cov[k, :dx, :dx], cov[k, :dx, dx:]
            gain = np.linalg.solve(sxx, sxu).T
            c = cov[k, dx:, dx:] - gain @ sxu
            scaled = cov[k].copy()
            scaled[dx:, dx:] = gain @ sxu + f * c
            joint.append(np.log(weights[k]) + multivariate_normal(means[k], scaled).logpdf(np.hstack([x, u])))
        marginal = [np.log(weights[k]) + multivariate_normal(means[k, :dx], cov[k, :dx, :dx]).logpdf(x)
                    for k in range(len(weights))]
        expected = logsumexp(joint, axis=0) - logsumexp(marginal, axis=0)
        np.testing.assert_allclose(cond.log_prob(u, l, f), expected, rtol=1e-10, atol=1e-10)
    both = cond.log_prob_widths(u, l, (1.0, 16.0))
    np.testing.assert_allclose(both[0], cond.log_prob(u, l, 1.0), rtol=1e-12)
    np.testing.assert_allclose(both[1], cond.log_prob(u, l, 16.0), rtol=1e-12)
    # responsibilities are a distribution over the components
    np.testing.assert_allclose(np.exp(cond.log_resp(l)).sum(axis=1), 1.0, rtol=1e-12)


def test_a_nan_is_not_dropped():
    """The compiled log-sum-exp keeps a NaN instead of skipping its term."""
    rng = np.random.default_rng(2)
    weights, means, cov = _mixture(rng)
    cond = ConditionalGaussians(weights, means[:, 2:], cov, 2)
    x, u = rng.normal(size=(5, 2)), rng.normal(size=(5, 3))
    u[3, 1] = np.nan
    lp = cond.log_prob(u, x[None] - means[:, None, :2])
    assert np.isnan(lp[3]) and np.all(np.isfinite(np.delete(lp, 3)))
