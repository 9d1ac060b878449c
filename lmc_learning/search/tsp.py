"""TSHIX: samples of the exploration distribution, ordered by an open TSP path, smoothed.

``n_samples`` draws from the distribution, an open TSP path from the start through all of them (LKH via
``elkai``; nearest neighbour + 2-opt if it raises), resampled by arc length and smoothed with a
Savitzky-Golay filter (:func:`plan_tshix`). Distances count yaw as ``yaw_scale`` m/rad.
"""
from __future__ import annotations

import numpy as np

from .frame import metric_scale
from .timing import DEFAULT_SPEED, DEFAULT_YAW_SPEED, check_start, clip_to_workspace, time_parametrize

#: largest integer edge weight handed to LKH (x PRECISION 100 must stay far below 2**31)
_LKH_MAX_WEIGHT = 100_000


def distance_matrix(points, scale):
    """Pairwise distances of ``points * scale``.

    Parameters
    ----------
    points : array, shape (n, d)
        m, m[, rad].
    scale : array, shape (d,)
        Factors to lengths (:func:`lmc_learning.search.frame.metric_scale`).

    Returns
    -------
    dist : array, shape (n, n)
        m.
    """
    p = np.asarray(points, dtype=float) * scale
    return np.linalg.norm(p[:, None, :] - p[None, :, :], axis=-1)


def open_path_length(points, order, scale=None):
    """float: length of the open path visiting ``points[order]`` in turn (m; yaw scaled by ``scale``)."""
    p = np.asarray(points, dtype=float)[np.asarray(order)]
    if scale is not None:
        p = p * scale
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def nearest_neighbour_2opt(dist, start_index=0, max_passes=100):
    """Open TSP path by nearest neighbour then 2-opt (the fallback solver).

    Parameters
    ----------
    dist : array, shape (n, n)
        Symmetric distances.
    start_index : int
        The path starts here; its end is free.
    max_passes : int

    Returns
    -------
    order : array of int, shape (n,)
        A permutation of ``0..n-1`` starting with ``start_index``.
    """
    n = len(dist)
    unvisited = np.ones(n, dtype=bool)
    order = [start_index]
    unvisited[start_index] = False
    for _ in range(n - 1):
        row = np.where(unvisited, dist[order[-1]], np.inf)
        nxt = int(np.argmin(row))
        order.append(nxt)
        unvisited[nxt] = False
    order = np.asarray(order)
    for _ in range(max_passes):
        improved = False
        for i in range(1, n - 1):
            a, b = order[i - 1], order[i]
            j = np.arange(i + 1, n)
            c = order[j]
            d_next = np.where(j + 1 < n, order[np.minimum(j + 1, n - 1)], -1)
            old = dist[a, b] + np.where(d_next >= 0, dist[c, np.maximum(d_next, 0)], 0.0)
            new = dist[a, c] + np.where(d_next >= 0, dist[b, np.maximum(d_next, 0)], 0.0)
            gain = old - new
            k = int(np.argmax(gain))
            if gain[k] > 1e-12 * max(1.0, dist[a, b]):
                jj = j[k]
                order[i:jj + 1] = order[i:jj + 1][::-1]
                improved = True
        if not improved:
            break
    return order


def lkh_tour(points, runs=1, max_trials=50, initial_period=50):
    """Closed TSP tour by LKH (``elkai``) on Euclidean coordinates.

    The TSPLIB problem is ``EUC_2D`` (d = 2) or ``EUC_3D`` (d = 3) with the coordinates scaled so the box
    diagonal is ``_LKH_MAX_WEIGHT`` integer units (LKH rounds each distance to an integer and multiplies it
    by its PRECISION, 100, in C ``int``: much larger values overflow and abort the whole process in an
    assertion, which no ``except`` can catch). The problem is handed to ``elkai._elkai.solve_problem``, the
    function elkai's public ``Coordinates2D.solve_tsp`` wraps, because only it takes LKH parameters:
    LKH's defaults (``MAX_TRIALS = n``, ``INITIAL_PERIOD = n/2``) took 0.7 s for 300 points here, 50/50
    takes 0.08 s and gave the same tour length on 300 and 500 Gaussian points. If that function is not
    there, the public ``Coordinates2D`` API is used (2-D only).

    Parameters
    ----------
    points : array, shape (n, d)
        Coordinates in one length unit (scale yaw before).
    runs, max_trials, initial_period : int
        LKH's RUNS, MAX_TRIALS, INITIAL_PERIOD.

    Returns
    -------
    tour : list of int, length n
        A cyclic order of ``0..n-1`` (no repeat of the first).
    """
    import elkai  # here, so that a missing elkai is an ImportError that tsp_open_path falls back from

    p = np.asarray(points, dtype=float)
    n, d = p.shape
    if n < 3:
        raise ValueError("LKH needs at least 3 points")
    if d not in (2, 3):
        raise ValueError(f"LKH tour: expected 2-D or 3-D points, got {d}-D")
    span = float(np.linalg.norm(p.max(axis=0) - p.min(axis=0)))
    if not span > 0:
        raise ValueError("all points coincide")
    q = np.rint((p - p.min(axis=0)) * (_LKH_MAX_WEIGHT / span)).astype(np.int64)
    low = getattr(getattr(elkai, "_elkai", None), "solve_problem", None)
    if low is None:
        if d != 2:
            raise RuntimeError("elkai without solve_problem: only 2-D tours")
        coords = {i: (float(x), float(y)) for i, (x, y) in enumerate(q)}
        sol = elkai.Coordinates2D(coords).solve_tsp(runs=runs)
        return [int(i) for i in sol[:-1]]
    params = (f"RUNS = {int(runs)}\nPROBLEM_FILE = :stdin:\nMAX_TRIALS = {int(max_trials)}\n"
              f"INITIAL_PERIOD = {int(initial_period)}\n")
    problem = (f"TYPE : TSP\nDIMENSION : {n}\nEDGE_WEIGHT_TYPE : EUC_{d}D\nNODE_COORD_SECTION\n"
               + "".join(f"{i + 1} " + " ".join(str(int(v)) for v in row) + "\n" for i, row in enumerate(q)))
    sol = low(params, problem)
    return [int(i) - 1 for i in sol]


def tsp_open_path(points, start_index=0, yaw_scale=0.05, runs=1):
    """Short open path from ``points[start_index]`` through all points (end free).

    LKH's closed tour (:func:`lkh_tour`) cut at the start, dropping the longer of the start's two tour
    edges: at most one edge longer than the optimal open path (a dummy node at distance 0 from the start
    would make it exact, but needs an explicit distance matrix, which made LKH 5-10 times slower). If LKH
    raises, or there are fewer than 3 points, the fallback is :func:`nearest_neighbour_2opt`.

    Parameters
    ----------
    points : array, shape (n, d)
        m, m[, rad].
    start_index : int
    yaw_scale : float
        Length equivalent of one radian of yaw in the distance, m/rad (d = 3).
    runs : int
        LKH runs.

    Returns
    -------
    order : array of int, shape (n,)
        Permutation of ``0..n-1`` starting with ``start_index``.
    solver : str
        ``"lkh"``, ``"nn+2opt"`` or ``"trivial"`` (one point).
    """
    p = np.asarray(points, dtype=float)
    n = len(p)
    if n == 1:
        return np.array([start_index]), "trivial"
    scaled = p * metric_scale(p.shape[1], yaw_scale)
    try:
        tour = lkh_tour(scaled, runs)
        if sorted(tour) != list(range(n)):
            raise RuntimeError("LKH returned a tour that is not a permutation")
        k = tour.index(start_index)
        cyc = tour[k:] + tour[:k]  # starts at the start; its tour neighbours are cyc[1] and cyc[-1]
        here = scaled[start_index]
        if np.linalg.norm(scaled[cyc[1]] - here) > np.linalg.norm(scaled[cyc[-1]] - here):
            cyc = [cyc[0]] + cyc[1:][::-1]  # drop the longer edge: leave along the shorter one
        return np.asarray(cyc, dtype=int), "lkh"
    except Exception:  # noqa: BLE001 - any solver failure falls back, by design
        dist = distance_matrix(p, metric_scale(p.shape[1], yaw_scale))
        return nearest_neighbour_2opt(dist, start_index), "nn+2opt"


def resample_polyline(waypoints, spacing, yaw_scale=0.05):
    """Points at equal arc length along a polyline.

    Parameters
    ----------
    waypoints : array, shape (m, d)
    spacing : float
        m (yaw counted as ``yaw_scale`` m/rad).
    yaw_scale : float

    Returns
    -------
    resampled : array, shape (k, d)
        First and last waypoints included.
    """
    w = np.asarray(waypoints, dtype=float)
    scale = metric_scale(w.shape[1], yaw_scale)
    seg = np.linalg.norm(np.diff(w * scale, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return w[:1].copy()
    keep = np.concatenate([[True], seg > 0])
    s_new = np.linspace(0.0, s[-1], max(2, int(np.ceil(s[-1] / spacing)) + 1))
    return np.column_stack([np.interp(s_new, s[keep], w[keep, j]) for j in range(w.shape[1])])


def savgol_smooth_path(waypoints, spacing, window, polyorder=3, yaw_scale=0.05):
    """Savitzky-Golay smoothing of a path resampled at equal arc length.

    Parameters
    ----------
    waypoints : array, shape (m, d)
        m, m[, rad].
    spacing : float
        Arc length between resampled points, m.
    window : float
        Filter window as an arc length, m; turned into an odd number of points >= polyorder + 2.
    polyorder : int
    yaw_scale : float
        m/rad, for d = 3.

    Returns
    -------
    smoothed : array, shape (k, d)
        ``mode="interp"``: the ends are fitted, not padded, so they stay close to the originals.
    """
    # scipy.signal takes about a second to import; importing it here keeps ``import lmc_learning.search``
    # cheap for the ``lmc`` command, which needs METHODS to build its parser for every subcommand
    from scipy.signal import savgol_filter

    path = resample_polyline(waypoints, spacing, yaw_scale)
    n = len(path)
    win = int(round(window / spacing)) | 1
    win = max(win, polyorder + 2 + ((polyorder + 2) % 2 == 0))
    if n < win:
        return path
    return savgol_filter(path, win, polyorder, axis=0, mode="interp")


def plan_tshix(distribution, start_xy, rng, n_samples=300, spacing=0.25e-3, smooth_window=2e-3, polyorder=3,
               yaw_scale=0.05, tsp_runs=1, duration=None, speed=DEFAULT_SPEED, yaw_speed=DEFAULT_YAW_SPEED,
               workspace=None, n_shells=1, info=None):
    """TSHIX: sample the exploration distribution, order the samples by TSP, smooth the tour.

    Parameters
    ----------
    distribution : SearchDistribution or SearchRegion
        Search frame (origin at the start).
    start_xy : array, shape (d,)
        World state of the start (x, y[, yaw]), m[, rad]; the origin of the search frame.
    rng : numpy.random.Generator
    n_samples : int
        Number of samples N (thesis: success saturates from about 300).
    spacing : float
        Arc-length resolution of the output, m.
    smooth_window : float
        Savitzky-Golay window as an arc length, m.
    polyorder : int
    yaw_scale : float
        m/rad weight of yaw in the TSP distance and the arc length (d = 3).
    tsp_runs : int
    duration : float or None
        None (default, the thesis): one tour. A time budget in s: when a tour ends before it, another
        ``n_samples`` are drawn and toured from where the last one ended, until the path lasts
        ``duration`` at ``speed`` / ``yaw_speed``.
    speed, yaw_speed : float
        m/s, rad/s; only used with ``duration``.
    workspace : (lo, hi) or None
        World x-y box (m); the start must be inside, the path is clipped to it.
    n_shells : int
        1 (default, the thesis): one TSP tour over all N samples. K > 1: density-ordered tour -- the N samples
        are ranked by the distribution's density and split into K blocks of equal count (equal probability
        mass, growing area: the densest first), and each block is toured by TSP from where the previous one
        ended. The hole is distributed like the samples, so visiting the dense blocks first lowers the
        expected time to find it; an unordered tour reaches the centre at a random time.
    info : dict or None
        Filled with ``samples_world`` (N, d), ``tour_world`` (N+1, d), ``tsp_solver``, ``tour_length`` (m)
        of the first tour, and ``n_tours``.

    Returns
    -------
    waypoints : array, shape (m, d)
        World frame, starting near ``start_xy``.
    """
    start = check_start(start_xy, distribution.dim, workspace)
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    if int(n_shells) < 1:
        raise ValueError(f"n_shells must be >= 1, got {n_shells}")
    here = np.zeros(distribution.dim)
    pieces, n_tours = [], 0
    while True:
        samples = distribution.sample(int(n_samples), rng)
        if n_shells > 1:
            rank = np.argsort(-distribution.pdf(samples), kind="stable")
            blocks = [samples[b] for b in np.array_split(rank, min(int(n_shells), len(samples)))]
        else:
            blocks = [samples]
        tours, cur = [], here
        for block in blocks:
            pts = np.vstack([cur[None], block])
            order, solver = tsp_open_path(pts, 0, yaw_scale, tsp_runs)
            tours.append(pts[order] if not tours else pts[order][1:])
            cur = pts[order][-1]
        tour = np.vstack(tours)
        smoothed = savgol_smooth_path(tour, spacing, smooth_window, polyorder, yaw_scale)
        if n_tours == 0 and info is not None:
            info.update(samples_world=samples + start, tour_world=tour + start, tsp_solver=solver,
                        tour_length=open_path_length(tour, np.arange(len(tour)),
                                                     metric_scale(tour.shape[1], yaw_scale)))
        pieces.append(smoothed if n_tours == 0 else smoothed[1:])
        here = smoothed[-1]
        n_tours += 1
        path = np.vstack(pieces)
        if duration is None or time_parametrize(path, speed, yaw_speed)[-1] >= duration or n_tours >= 1000:
            break
    if info is not None:
        info["n_tours"] = n_tours
    return clip_to_workspace(path + start, workspace)
