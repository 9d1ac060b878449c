"""Features of the AR-HMM: what a demonstration becomes before EM, and the containers EM works on.

* :func:`demo_features` -- state ``s`` and input ``a`` of one demonstration, block-averaged to the model rate;
* :func:`block_factor` -- how many source samples one block averages (the online switcher uses it too);
* :class:`SequenceData` -- several feature sequences flattened to transitions, with the indices to pad them;
* :func:`segments` -- contiguous runs of one label, the segmentation's output form.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = ["STATE_FEATURES", "INPUT_FEATURES", "demo_features", "block_factor", "SequenceData", "segments"]

#: dimension of each state feature ``s`` can be built from
STATE_FEATURES = {"position": 3, "rotation": 3}
#: dimension of each input feature ``a`` can be built from
INPUT_FEATURES = {"force": 3, "torque": 3}


def demo_features(demo, state=("position",), inputs=("force",), rate_hz=50.0):
    """State and input features of one demonstration, block-averaged to ``rate_hz``.

    Parameters
    ----------
    demo : lmc_msgs_py.demo.Demo
    state : tuple of str
        Parts of the pose forming ``s``, in order: ``"position"`` (m, world frame) and/or ``"rotation"``
        (rotation vector of ``R_world_tcp(t) R_world_tcp(0)^-1``, rad, world frame).
    inputs : tuple of str
        Parts of the wrench forming ``a``: ``"force"`` (N, world frame) and/or ``"torque"`` (N m).
    rate_hz : float or None
        Target rate; the demo is averaged over blocks of ``round(source_rate / rate_hz)`` samples.
        ``None`` keeps every sample.

    Returns
    -------
    s : array, shape (m, ds)
    a : array, shape (m, da)
    t : array, shape (m,)
        Mean time of each block, s.
    """
    n = len(demo.t)
    if n < 2:
        raise ValueError(f"Demo {demo.name!r} has {n} sample(s); at least 2 are needed")
    parts_s = []
    for name in state:
        if name == "position":
            parts_s.append(np.asarray(demo.position_world, float))
        elif name == "rotation":
            rot = Rotation.from_quat(np.asarray(demo.quat_xyzw, float))
            parts_s.append((rot * rot[0].inv()).as_rotvec())
        else:
            raise ValueError(f"state feature {name!r} unknown; choose from {sorted(STATE_FEATURES)}")
    parts_a = []
    for name in inputs:
        if name == "force":
            parts_a.append(np.asarray(demo.force_world, float))
        elif name == "torque":
            parts_a.append(np.asarray(demo.torque_world, float))
        else:
            raise ValueError(f"input feature {name!r} unknown; choose from {sorted(INPUT_FEATURES)}")
    s = np.hstack(parts_s)
    a = np.hstack(parts_a)
    t = np.asarray(demo.t, float)
    if not (np.all(np.isfinite(s)) and np.all(np.isfinite(a)) and np.all(np.isfinite(t))):
        raise ValueError(f"Demo {demo.name!r} contains NaN or inf in its pose, wrench or stamps")
    factor = block_factor(t, rate_hz)
    if factor > 1:
        starts = np.arange(0, n, factor)
        counts = np.diff(np.append(starts, n))[:, None]
        s = np.add.reduceat(s, starts, axis=0) / counts
        a = np.add.reduceat(a, starts, axis=0) / counts
        t = np.add.reduceat(t, starts) / counts[:, 0]
    return s, a, t


def block_factor(t, rate_hz):
    """Samples per block when a stream stamped ``t`` is averaged down to ``rate_hz``.

    Parameters
    ----------
    t : array, shape (n,)
        Sample stamps, s, increasing.
    rate_hz : float or None
        Target rate, Hz; None keeps every sample.

    Returns
    -------
    factor : int
        ``max(1, round(source_rate / rate_hz))`` with ``source_rate = 1 / median(diff(t))``; 1 when
        ``rate_hz`` is None or there are fewer than 2 stamps.

    Raises
    ------
    ValueError
        The median stamp interval is not positive.
    """
    if rate_hz is None or len(t) < 2:
        return 1
    dt = float(np.median(np.diff(t)))
    if dt <= 0:
        raise ValueError("demo stamps must increase")
    return max(1, int(round((1.0 / dt) / float(rate_hz))))

class SequenceData:
    """Several feature sequences as one flat array of transitions ``s_t -> s_{t+1}``, and how to pad it back.

    Parameters
    ----------
    seqs_s : sequence of array, shape (n_d, ds)
        State features per sequence, at the model rate.
    seqs_a : sequence of array, shape (n_d, da)
        Input features per sequence; ``a_t`` drives the transition out of ``s_t``.

    Attributes
    ----------
    lengths : array of int, shape (n_seq,)
        Transitions per sequence (``n_d - 1``).
    s_prev, s_next : array, shape (n, ds)
        ``s_t`` and ``s_{t+1}`` of every transition, sequences one after the other.
    a : array, shape (n, da)
        ``a_t`` of every transition.
    n, n_seq, t_max : int
        Transitions in all, sequences, transitions of the longest sequence.
    d_idx, t_idx : array of int, shape (n,)
        Sequence and step of every transition (for padded (n_seq, t_max, ...) arrays).
    first : array of bool, shape (n,)
        The first transition of a sequence (where ``π`` applies instead of a transition matrix).
    """

    def __init__(self, seqs_s, seqs_a):
        self.lengths = np.array([len(s) - 1 for s in seqs_s])
        self.s_prev = np.vstack([s[:-1] for s in seqs_s])
        self.s_next = np.vstack([s[1:] for s in seqs_s])
        self.a = np.vstack([a[:-1] for a in seqs_a])
        self.n = int(self.lengths.sum())
        self.n_seq = len(seqs_s)
        self.t_max = int(self.lengths.max())
        self.d_idx = np.repeat(np.arange(self.n_seq), self.lengths)
        self.t_idx = np.concatenate([np.arange(n) for n in self.lengths])
        self.first = self.t_idx == 0


def segments(labels, t):
    """Contiguous runs of one label.

    Parameters
    ----------
    labels : array of int, shape (n,)
    t : array, shape (n,)
        Sample times, s.

    Returns
    -------
    list of dict
        ``{"phase": int, "t_start": float, "t_end": float}`` per run; ``t_end`` is the start of the next run
        (the last run ends at ``t[-1]``).
    """
    labels = np.asarray(labels)
    t = np.asarray(t, float)
    if labels.shape != t.shape or labels.ndim != 1:
        raise ValueError(f"labels and t must be 1-D of equal length, got {labels.shape} and {t.shape}")
    if len(labels) == 0:
        return []
    change = np.flatnonzero(labels[1:] != labels[:-1]) + 1
    starts = np.concatenate([[0], change])
    ends = np.concatenate([change, [len(labels) - 1]])
    return [{"phase": int(labels[s]), "t_start": float(t[s]), "t_end": float(t[e])}
            for s, e in zip(starts, ends)]
