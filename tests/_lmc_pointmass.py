"""A tiny floating-tool simulator for controller tests: a gravity-compensated point mass with a rotational
inertia, penalty contacts with a V-groove (valley along y, plates sloping down towards x = 0) or a floor.

Not the project's physics (that is PyBullet in lmc_sim_bridge): just enough to give the controllers
known answers without ROS or a simulator.
"""
import numpy as np

from lmc_control.impedance import rotate_world
from lmc_msgs_py.demo import Demo

SLOPE = np.deg2rad(30.0)


def valley_force(position, velocity, slope=SLOPE, k_env=2e4, d_env=50.0, center_x=0.0):
    """Force (N, world) of a V-groove z = |x - center_x| tan(slope) on a point at ``position``."""
    f = np.zeros(3)
    for sign in (1.0, -1.0):
        n = np.array([-sign * np.sin(slope), 0.0, np.cos(slope)])
        depth = -(n @ (position - [center_x, 0.0, 0.0]))
        if depth > 0:
            f += max(k_env * depth - d_env * (n @ velocity), 0.0) * n
    return f


def floor_force(position, velocity, height=0.0, k_env=2e4, d_env=50.0):
    """Force of a floor z = height."""
    depth = height - position[2]
    return np.array([0.0, 0.0, max(k_env * depth - d_env * velocity[2], 0.0)]) if depth > 0 else np.zeros(3)


def free_force(position, velocity):
    return np.zeros(3)


def simulate(controller, position, quat_xyzw=(0.0, 0.0, 0.0, 1.0), env=valley_force, dt=0.002, duration=10.0,
             mass=1.0, inertia=0.01, stop_when_done=True):
    """Run ``controller`` (reset/update API) on the point mass; returns a dict and a Demo of the run."""
    p, q = np.array(position, float), np.array(quat_xyzw, float)
    v, w = np.zeros(3), np.zeros(3)
    controller.reset(p, q, 0.0)
    rows, peak = [], 0.0
    t = 0.0
    for k in range(int(round(duration / dt))):
        t = k * dt
        f_env = env(p, v)
        wrench = controller.update(t, p, q, v, w, f_env, np.zeros(3))
        rows.append((t, *p, *q, *f_env))
        peak = max(peak, float(np.linalg.norm(f_env)))
        if stop_when_done and controller.done:
            break
        v = v + dt * (wrench[:3] + f_env) / mass
        p = p + dt * v
        w = w + dt * wrench[3:] / inertia
        q = rotate_world(q, dt * w)
    a = np.array(rows)
    demo = Demo(t=a[:, 0], position_world=a[:, 1:4], quat_xyzw=a[:, 4:8], force_world=a[:, 8:11],
                torque_world=np.zeros((len(a), 3)), name="pointmass")
    return {"position": p, "quat_xyzw": q, "t": t, "reason": controller.reason, "done": controller.done,
            "peak_force": peak}, demo


def valley_phase(**execution):
    """A valid lmc-policy/1 phase: down (-z) at 2 cm/s, compliant across the valley (x), stiff in y and z."""
    phase = {
        "name": "descend",
        "translation": {"desired_direction": [0.0, 0.0, -1.0], "speed": 0.02, "compliant_axes": [[1.0, 0.0, 0.0]],
                        "stiffness": [[0.0, 0.0, 0.0], [0.0, 500.0, 0.0], [0.0, 0.0, 500.0]],
                        "damping": [[40.0, 0.0, 0.0], [0.0, 40.0, 0.0], [0.0, 0.0, 40.0]]},
        "rotation": {"desired_direction": None, "speed": 0.0, "compliant_axes": [],
                     "stiffness": [[5.0, 0.0, 0.0], [0.0, 5.0, 0.0], [0.0, 0.0, 5.0]],
                     "damping": [[0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 0.5]]},
        "pitch": None,
    }
    if execution:
        phase["execution"] = dict(execution)
    return phase


def valley_policy(**execution):
    return {"schema": "lmc-policy/1", "frame": "world", "source": {"bags": []}, "phases": [valley_phase(**execution)]}


def hmm_policy(n_phases, hmm_block):
    """A policy of ``n_phases`` valley LMC phases (``phase0`` ...) that carries ``hmm_block`` (not validated)."""
    phases = []
    for i in range(n_phases):
        ph = valley_phase()
        ph["name"] = f"phase{i}"
        phases.append(ph)
    pol = valley_policy()
    pol["phases"] = phases
    pol["hmm"] = hmm_block
    return pol


def descend_then_sideways_policy():
    """Two phases: descend 1 cm (goal_distance), then slide along +x compliant in z (a valid lmc-policy/1)."""
    first = valley_phase(goal_distance=0.01)
    second = valley_phase()
    second["name"] = "sideways"
    second["translation"]["desired_direction"] = [1.0, 0.0, 0.0]
    second["translation"]["compliant_axes"] = [[0.0, 0.0, 1.0]]
    second["translation"]["stiffness"] = np.diag([500.0, 500.0, 0.0]).tolist()
    pol = valley_policy()
    pol["phases"] = [first, second]
    return pol
