"""The dict form of an :class:`~lmc_learning.hmm.model.InputDrivenARHMM`: the policy file's ``hmm:`` block.

Plain types only (lists, floats, str), so the block goes through YAML and JSON unchanged;
:func:`model_from_dict` validates every field and names the one that is wrong.
"""
from __future__ import annotations

import numpy as np

__all__ = ["model_to_dict", "model_from_dict"]


def model_to_dict(model):
    """Plain-type form (lists, floats, str) of a fitted model, for the policy file's ``hmm:`` block.

    Parameters
    ----------
    model : InputDrivenARHMM
        Fitted.

    Returns
    -------
    dict
        Settings (``n_phases``, ``transitions``, ``state``, ``inputs``, ``rate_hz`` ...) and the learned
        ``startprob``, ``transition_weights`` (on the physical features) and ``dynamics`` (``A``, ``B``,
        ``covar`` per phase), plus ``log_likelihood`` and ``converged``.
    """
    return {
        "model": "input_driven_arhmm",
        "n_phases": int(model.n_phases_),
        "transitions": model.transitions,
        "autoregression": model.autoregression,
        "state": list(model.state),
        "inputs": list(model.inputs),
        "rate_hz": None if model.rate_hz is None else float(model.rate_hz),
        "covariance_type": model.covariance_type,
        "input_gain": model.input_gain,
        "startprob": model.startprob_.tolist(),
        "transition_weights": model.transition_weights_.tolist(),
        "dynamics": [{"A": model.A_[k].tolist(), "B": model.B_[k].tolist(),
                      "covar": model.covars_[k].tolist()}
                     for k in range(model.n_phases_)],
        "log_likelihood": float(model.log_likelihood_),
        "converged": bool(model.converged_),
    }


def model_from_dict(d, cls):
    """See :func:`_model_from_dict`; any malformed field (wrong type, missing key, nested garbage) is a
    ValueError whose message names the ``hmm`` field, never another exception type."""
    if not isinstance(d, dict):
        raise ValueError(f"hmm: expected a mapping, got {type(d).__name__}")
    try:
        return _model_from_dict(d, cls)
    except ValueError:
        raise
    except KeyError as exc:
        raise ValueError(f"hmm: missing field {exc.args[0]!r}") from None
    except (TypeError, AttributeError, IndexError, OverflowError) as exc:
        raise ValueError(f"hmm: malformed block ({type(exc).__name__}: {' '.join(str(exc).split())[:120]})") \
            from None


def _model_from_dict(d, cls):
    """Inverse of :func:`model_to_dict`; checks shapes and says which field is wrong.

    Parameters
    ----------
    d : dict
        An ``hmm:`` block.
    cls : type
        The estimator class to build (:class:`~lmc_learning.hmm.model.InputDrivenARHMM`).

    Returns
    -------
    model : cls
        Ready for prediction and :class:`~lmc_learning.hmm.online.OnlinePhaseFilter`; no training data
        (``train_gamma_`` is None).

    Raises
    ------
    ValueError
        A field is missing, has the wrong shape, is not finite, or a covariance is not positive definite.
    """
    try:
        k = int(d["n_phases"])
        model = cls(n_phases=k, transitions=d["transitions"],
                    autoregression=d.get("autoregression", "identity"),
                    state=tuple(d["state"]), inputs=tuple(d["inputs"]), rate_hz=d.get("rate_hz"),
                    covariance_type=d.get("covariance_type", "full"),
                    input_gain=d.get("input_gain", "phase"))
    except KeyError as exc:
        raise ValueError(f"hmm: missing field {exc.args[0]!r}") from None
    model._check_params()
    ds, da = model._n_state, model._n_input
    p = {"input": da + 1, "state": ds + 1, "fixed": 1}[model.transitions]

    def arr(value, shape, where):
        a = np.asarray(value, dtype=float)
        if a.shape != shape:
            raise ValueError(f"hmm.{where}: expected shape {shape}, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"hmm.{where}: contains NaN or inf")
        return a

    model.startprob_ = arr(d["startprob"], (k,), "startprob")
    if np.any(model.startprob_ < 0) or abs(model.startprob_.sum() - 1.0) > 1e-6:
        raise ValueError(f"hmm.startprob: expected probabilities (>= 0, summing to 1), got "
                         f"{model.startprob_.tolist()}")
    model.transition_weights_ = arr(d["transition_weights"], (k, k, p), "transition_weights")
    dyn = d["dynamics"]
    if len(dyn) != k:
        raise ValueError(f"hmm.dynamics: expected {k} entries, got {len(dyn)}")
    model.A_ = np.stack([arr(e["A"], (ds, ds), f"dynamics[{i}].A") for i, e in enumerate(dyn)])
    model.B_ = np.stack([arr(e["B"], (ds, da + 1), f"dynamics[{i}].B") for i, e in enumerate(dyn)])
    model.covars_ = np.stack([arr(e["covar"], (ds, ds), f"dynamics[{i}].covar")
                              for i, e in enumerate(dyn)])
    for i, c in enumerate(model.covars_):
        if np.any(np.linalg.eigvalsh(0.5 * (c + c.T)) <= 0):
            raise ValueError(f"hmm.dynamics[{i}].covar: not positive definite")
    model.n_phases_ = k
    model.log_likelihood_ = float(d.get("log_likelihood", np.nan))
    model.converged_ = bool(d.get("converged", True))
    model.monitor_ = []
    model.n_iter_ = 0
    model.n_samples_ = 0
    model.train_gamma_ = None
    return model
