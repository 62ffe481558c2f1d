"""Scripted Jacobian-IK expert for Franka Kitchen (gymnasium-robotics FrankaKitchen-v1).

Subtasks: "microwave", "kettle", "light switch", "slide cabinet", in any order.

Control scheme: the env turns action ``a`` (9-dim, in [-1, 1]) into the position target
``q_obs + 2 * a * dt`` (dt = 0.08 s) where ``q_obs`` is the last (noisy) observed robot joint vector.
The expert keeps its own running joint target ``q_des`` and sends ``a = (q_des - q_obs) / (2 dt)``, so
the servo target is exactly ``q_des``. Every step a damped-least-squares (DLS) IK update computed from
the *measured* end-effector pose error is integrated onto ``q_des``; this integral action removes the
gravity sag of the (uncompensated) position servos. Joints are clamped at their limits, and a null-space
pull keeps the arm near a per-subtask nominal posture.

Each subtask is a short list of phases (Cartesian waypoints with a gripper command, pure waits, or a
joint-space "go home"). Object positions are read from the MuJoCo model (sites / joints) when the
subtask starts. Measured (benchmarks/results/experts/experts.md): every subtask alone, and about 90% of
four-subtask chains with random orders and start noise; the misses are kettle grasps.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .kitchen import SUBTASKS, velocity_action

N_ARM = 7
GRIP_OPEN, GRIP_CLOSED = 0.04, 0.0


# --------------------------------------------------------------------------- math
def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rot_err(r_des, r_cur):
    """World-frame rotation vector taking r_cur to r_des."""
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, (r_des @ r_cur.T).ravel())
    v = np.zeros(3)
    mujoco.mju_quat2Vel(v, q, 1.0)
    return v


def _rot_step(r_from, r_to, max_ang):
    """Rotate r_from toward r_to by at most max_ang (about a fixed world axis)."""
    v = _rot_err(r_to, r_from)
    ang = np.linalg.norm(v)
    if ang <= max_ang:
        return r_to.copy()
    q = np.zeros(4)
    mujoco.mju_axisAngle2Quat(q, v / ang, max_ang)
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3) @ r_from


# Gripper pointing forward (+y world), fingers separated along world x (home pose).
R_FWD = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
# Gripper pointing down (-z world), fingers separated along world y.
R_DOWN = np.column_stack([[-1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]])


# --------------------------------------------------------------------------- expert
class KitchenIKExpert:
    """Scripted expert. ``act(kitchen)`` takes the FrankaKitchen env itself (``MsciKitchenEnv.kitchen``)
    and resets itself after each env reset. ``order`` is the sequence of subtasks to perform; between
    subtasks the arm returns to its home posture. The kettle is lifted by its handle, not pushed.
    """

    def __init__(
        self,
        order=SUBTASKS,
        lin_speed=0.035,
        ang_speed=0.15,
        damping=0.05,
        null_gain=0.05,
        home_between=True,
        mw_params=(1.1, 1.0, 0.3),
    ):
        for t in order:
            if t not in SUBTASKS:
                raise ValueError(f"unsupported subtask {t!r}")
        self.order = list(order)
        self.lin_speed, self.ang_speed = lin_speed, ang_speed  # per env step
        self.damping, self.null_gain = damping, null_gain
        self.home_between = home_between
        self.mw_params = mw_params  # microwave grasp: (pitch, yaw, door-yaw follow)
        self._env_id = None

    # ---------------------------------------------------------------- setup
    def reset(self, kitchen):
        u = kitchen
        self.m, self.d = u.model, u.data
        self.dt = u.robot_env.dt
        self.kd = mujoco.MjData(self.m)  # scratch data for kinematics
        self.sid = mujoco.mj_name2id(self.m, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self.lo = self.m.jnt_range[:N_ARM, 0] + 0.02
        self.hi = self.m.jnt_range[:N_ARM, 1] - 0.02
        self.q_home = u.robot_env.init_qpos[:N_ARM].copy()
        self.q_des = self.d.qpos[:N_ARM].copy()
        self.q_nom = self.q_home.copy()
        self.grip = GRIP_OPEN
        pos, rot = self._ee()
        self.ref_pos, self.ref_rot = pos, rot
        self.queue = list(self.order)
        self.phases = []
        self.phase_t = 0
        self.current = None
        self.task = None
        self.done = False
        self._env_id = id(u)
        self._last_time = self.d.time

    def _ee(self):
        """Measured end-effector site pose (position, 3x3 rotation)."""
        kd = self.kd
        kd.qpos[:] = self.d.qpos
        mujoco.mj_kinematics(self.m, kd)
        mujoco.mj_comPos(self.m, kd)
        return kd.site_xpos[self.sid].copy(), kd.site_xmat[self.sid].reshape(3, 3).copy()

    def _site(self, name):
        return self.d.site(name).xpos.copy()

    def _jpos(self, name):
        return float(self.d.joint(name).qpos[0])

    # ---------------------------------------------------------------- plans
    # Phase tuples: ("cart", pos, rot, grip, tol, timeout)   Cartesian, closed loop
    #               ("jmove", pos, rot, grip, timeout)       joint-space move to IK pose
    #               ("cart_rel", dpos, grip, tol, timeout)   relative to current reference
    #               ("wait", steps, grip)
    #               ("home", grip, timeout)
    def _plan(self, task):
        P = []
        if task == "microwave":
            h = self._site("microhandle_site")  # vertical bar handle
            jid = self.m.joint("microwave").id
            hinge = self.d.xanchor[jid].copy()  # door axis = +z
            r = h - hinge
            # A horizontal gripper cannot reach the handle (joint 2 limit), so the
            # approach is pitched down.  The hand is also yawed so that the finger
            # closing axis has a large component along the pull direction: the bar
            # is then dragged by finger normal forces instead of friction only.
            p_, psi, follow = self.mw_params
            R = _rz(psi) @ _rx(-p_) @ R_FWD
            app = R[:, 2]
            P += [
                ("jmove", h - 0.12 * app, R, GRIP_OPEN, 60),
                ("cart", h - 0.12 * app, R, GRIP_OPEN, 0.01, 20),
                ("cart", h - 0.01 * app, R, GRIP_OPEN, 0.008, 30),
                ("wait", 6, GRIP_CLOSED),
            ]
            # Pull along the door arc (joint goes negative).
            for th in np.linspace(-0.1, -0.9, 9):
                p = hinge + _rz(th) @ (r - 0.01 * app)
                P.append(("cart", p, _rz(follow * th) @ R, GRIP_CLOSED, 0.03, 12))
            P += [("wait", 4, GRIP_OPEN), ("cart_rel", -0.1 * app, GRIP_OPEN, 0.03, 20)]
        elif task == "kettle":
            h = self._site("kettle_site")  # handle bar along x
            k = self.d.body("kettle").xpos.copy()
            goal = np.array([-0.23, 0.75, 1.62])  # OBS_ELEMENT_GOALS xyz
            off = h - k  # handle above kettle origin
            lift = 0.12
            P += [
                ("jmove", h + [0, 0, 0.15], R_DOWN, GRIP_OPEN, 60),
                ("cart", h + [0, 0, 0.15], R_DOWN, GRIP_OPEN, 0.02, 20),
                ("cart", h + [0, 0, 0.0], R_DOWN, GRIP_OPEN, 0.01, 30),
                ("wait", 8, GRIP_CLOSED),
                ("cart", h + [0, 0, lift], R_DOWN, GRIP_CLOSED, 0.03, 30),
                ("cart", goal + off + [0, 0, lift], R_DOWN, GRIP_CLOSED, 0.02, 60),
                ("cart", goal + off + [0, 0, 0.01], R_DOWN, GRIP_CLOSED, 0.015, 30),
                ("wait", 6, GRIP_OPEN),
                ("cart_rel", [0, 0, 0.12], GRIP_OPEN, 0.03, 20),
            ]
        elif task == "light switch":
            s = self._site("light_site")  # lever tip; push toward -x
            P += [
                ("jmove", s + [0.10, -0.03, 0.0], R_FWD, GRIP_CLOSED, 60),
                ("cart", s + [0.10, -0.03, 0.0], R_FWD, GRIP_CLOSED, 0.02, 20),
                ("cart", s + [0.06, -0.02, 0.0], R_FWD, GRIP_CLOSED, 0.01, 20),
                ("cart", s + [-0.09, -0.02, 0.0], R_FWD, GRIP_CLOSED, 0.02, 30),
                ("cart_rel", [0, -0.1, 0], GRIP_CLOSED, 0.03, 20),
            ]
        elif task == "slide cabinet":
            s = self._site("slide_site")  # vertical bar; slide +x
            P += [
                ("jmove", s + [-0.09, -0.12, -0.05], R_FWD, GRIP_CLOSED, 60),
                ("cart", s + [-0.09, -0.12, -0.05], R_FWD, GRIP_CLOSED, 0.02, 20),
                ("cart", s + [-0.07, 0.0, -0.05], R_FWD, GRIP_CLOSED, 0.01, 25),
                ("cart", s + [0.25, 0.0, -0.05], R_FWD, GRIP_CLOSED, 0.02, 40),
                ("cart_rel", [0, -0.12, 0], GRIP_CLOSED, 0.03, 20),
            ]
        P[-1] = ("retreat",) + tuple(P[-1])  # kept even if the task finishes early
        return P

    def _skip_to_retreat(self):
        """Task already registered as done by the env: drop remaining contact phases."""
        while self.phases and self.phases[0][0] != "retreat":
            self.phases.pop(0)
        self._next_phase()

    def _next_phase(self):
        self.phase_t = 0
        if self.phases:
            self.current = self.phases.pop(0)
            if self.current[0] == "retreat":
                self.current = self.current[1:]
            if self.current[0] == "cart_rel":  # resolve relative move now
                _, dp, grip, tol, tmo = self.current
                self.current = ("cart", self.ref_pos + np.asarray(dp), self.ref_rot, grip, tol, tmo)
            elif self.current[0] == "jmove":  # joint-space move to IK solution
                _, pos, rot, grip, tmo = self.current
                q_goal = self._solve_ik(pos, rot, self.q_des)
                self.q_nom = q_goal  # null-space posture for this subtask
                self.current = ("jmove", q_goal, pos, rot, grip, tmo)
            return
        if self.queue:
            task = self.queue.pop(0)
            self.task = task
            self.phases = self._plan(task)
            if self.home_between and task != self.order[0]:
                self.phases.insert(0, ("home", self.grip, 30))
            self._next_phase()
            return
        self.current = ("home", self.grip, 10**9)  # all done: hold home
        self.done = True

    # ---------------------------------------------------------------- control
    def _ik(self, pos_t, rot_t):
        """One DLS step toward the target pose, integrated onto q_des."""
        pos, rot = self._ee()
        jp = np.zeros((3, self.m.nv))
        jr = np.zeros((3, self.m.nv))
        mujoco.mj_jacSite(self.m, self.kd, jp, jr, self.sid)
        J = np.vstack([jp[:, :N_ARM], jr[:, :N_ARM]])
        ep = pos_t - pos
        n = np.linalg.norm(ep)
        if n > 0.05:
            ep *= 0.05 / n
        er = _rot_err(rot_t, rot)
        n = np.linalg.norm(er)
        if n > 0.3:
            er *= 0.3 / n
        e = np.concatenate([ep, er])
        JJt = J @ J.T + self.damping**2 * np.eye(6)
        Jpinv = J.T @ np.linalg.solve(JJt, np.eye(6))
        dq = Jpinv @ e
        null = np.eye(N_ARM) - Jpinv @ J
        dq += null @ (self.null_gain * (self.q_nom - self.q_des))
        q_meas = self.d.qpos[:N_ARM]
        self.q_des = np.clip(self.q_des + dq, self.lo, self.hi)
        self.q_des = np.clip(self.q_des, q_meas - 0.2, q_meas + 0.2)  # anti wind-up
        return np.linalg.norm(pos_t - pos), np.linalg.norm(_rot_err(rot_t, rot))

    def _solve_ik(self, pos_t, rot_t, q_seed, iters=300):
        """Kinematic (offline, scratch-data) IK solve for a pose, seeded at q_seed."""
        kd, q = self.kd, q_seed.copy()
        jp = np.zeros((3, self.m.nv))
        jr = np.zeros((3, self.m.nv))
        for _ in range(iters):
            kd.qpos[:N_ARM] = q
            mujoco.mj_kinematics(self.m, kd)
            mujoco.mj_comPos(self.m, kd)
            mujoco.mj_jacSite(self.m, kd, jp, jr, self.sid)
            J = np.vstack([jp[:, :N_ARM], jr[:, :N_ARM]])
            e = np.concatenate(
                [pos_t - kd.site_xpos[self.sid], _rot_err(rot_t, kd.site_xmat[self.sid].reshape(3, 3))]
            )
            if np.linalg.norm(e) < 1e-4:
                break
            Jp = J.T @ np.linalg.inv(J @ J.T + 2.5e-3 * np.eye(6))
            dq = 0.5 * Jp @ e + (np.eye(N_ARM) - Jp @ J) @ (0.05 * (self.q_home - q))
            q = np.clip(q + dq, self.lo, self.hi)
        return q

    def act(self, kitchen) -> np.ndarray:
        """The next velocity action (the env's ``joint_velocity`` mode)."""
        target = self.joint_target(kitchen)
        return velocity_action(target, kitchen.robot_env._last_robot_qpos, self.dt)

    def joint_target(self, kitchen) -> np.ndarray:
        """The next 9 joint servo targets (the env's ``joint_position`` mode): ``q_des`` and the gripper."""
        u = kitchen
        if self._env_id != id(u) or u.data.time < self._last_time:
            self.reset(kitchen)  # new env or env was reset
        self._last_time = u.data.time
        if self.current is None:
            self._next_phase()
        # Early exit: the env already counted the current subtask as completed.
        if (
            not self.done
            and self.task in u.episode_task_completions
            and any(p[0] == "retreat" for p in self.phases)
        ):
            self._skip_to_retreat()

        kind = self.current[0]
        self.phase_t += 1
        if kind == "wait":
            _, steps, self.grip = self.current
            self._ik(self.ref_pos, self.ref_rot)
            if self.phase_t >= steps:
                self._next_phase()
        elif kind == "home":
            _, self.grip, tmo = self.current
            step = np.clip(self.q_home - self.q_des, -0.12, 0.12)
            self.q_des = np.clip(self.q_des + step, self.lo, self.hi)
            self.ref_pos, self.ref_rot = self._ee()
            err = np.abs(self.q_home - self.d.qpos[:N_ARM]).max()
            if (err < 0.1 or self.phase_t >= tmo) and not self.done:
                self._next_phase()
        elif kind == "jmove":
            _, q_goal, pos_t, rot_t, self.grip, tmo = self.current
            self.q_des = self.q_des + np.clip(q_goal - self.q_des, -0.08, 0.08)
            self.ref_pos, self.ref_rot = self._ee()
            err = np.abs(q_goal - self.d.qpos[:N_ARM]).max()
            if err < 0.05 or self.phase_t >= tmo:
                self._next_phase()
        else:  # cart
            _, pos_t, rot_t, self.grip, tol, tmo = self.current
            d = pos_t - self.ref_pos
            n = np.linalg.norm(d)
            self.ref_pos = pos_t.copy() if n <= self.lin_speed else self.ref_pos + d * (self.lin_speed / n)
            self.ref_rot = _rot_step(self.ref_rot, rot_t, self.ang_speed)
            ep, er = self._ik(self.ref_pos, self.ref_rot)
            at_goal = np.allclose(self.ref_pos, pos_t) and ep < tol and er < 0.1
            if at_goal or self.phase_t >= tmo:
                self._next_phase()

        return np.concatenate([self.q_des, [self.grip, self.grip]])
