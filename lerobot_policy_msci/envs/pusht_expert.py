"""Sampling-based scripted expert for gym_pusht's PushT-v0.

Usage:
    expert = PushTPlannerExpert(np.random.default_rng(0))
    obs, info = env.reset(seed=0)
    expert.reset()                       # optional; a state mismatch also triggers a replan
    action = expert.act(env)             # env: the gym env (wrappers ok) or env.unwrapped

At each decision point the expert samples candidate push primitives
(contact point on the T outline + push direction + push length, with a collision-free
approach path around the block), simulates every candidate on a fresh pymunk space
initialised from the current env state, scores the final block pose against the goal
(mean keypoint distance; real coverage near the goal) and executes one of the best few,
chosen at random with the passed rng so that demonstrations are multimodal.

Measured: 200 of 200 seeded episodes succeed (coverage > 0.95) with LeRobot's PushT settings; see
benchmarks/results/experts/experts.md. The block's state is copied into a freshly built pymunk space for every
candidate (``env.space.copy()`` drifts), setting the block's angle before its position because pymunk
rotates about the centre of mass.
"""

from __future__ import annotations

import numpy as np
import pymunk
import shapely.geometry as sg
from pymunk.vec2d import Vec2d

# --- constants mirroring gym_pusht.envs.pusht.PushTEnv --------------------------------------
DT = 0.01  # physics step
N_SUBSTEPS = 10  # physics steps per env step (control_hz = 10)
K_P, K_V = 100.0, 20.0  # PD gains of the agent
AGENT_RADIUS = 15.0
SUCCESS_COVERAGE = 0.95  # env uses coverage > 0.95
GOAL_POSE = np.array([256.0, 256.0, np.pi / 4])
ARENA_LO, ARENA_HI = 5.0 + 2.0 + AGENT_RADIUS + 1.0, 506.0 - 2.0 - AGENT_RADIUS - 1.0

# T block: two boxes in the block's local frame (scale=30, length=4), same as PushTEnv.add_tee
BAR = [(-60.0, 30.0), (60.0, 30.0), (60.0, 0.0), (-60.0, 0.0)]
STEM = [(-15.0, 30.0), (-15.0, 120.0), (15.0, 120.0), (15.0, 30.0)]
KEYPOINTS_LOCAL = np.array(BAR + STEM)  # T corners (own order; only compared with GOAL_KEYPOINTS)
BOXES = np.array([[-60.0, 0.0, 60.0, 30.0], [-15.0, 30.0, 15.0, 120.0]])  # xmin, ymin, xmax, ymax
# Outline of the T (counter-clockwise), used to sample contact points with outward normals.
OUTLINE = np.array(
    [(-60, 0), (60, 0), (60, 30), (15, 30), (15, 120), (-15, 120), (-15, 30), (-60, 30)], dtype=float
)
T_COG_LOCAL = np.array([0.0, 45.0])  # body.center_of_gravity set by add_tee
T_MAX_RADIUS = 77.0  # max distance of the outline from the CoG
# The best pushes the planner picks among at random, so that its demos are multimodal (1: always the best).
PUSHT_TOP_K = 4


def _rot(a: float) -> np.ndarray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s], [s, c]])


GOAL_KEYPOINTS = KEYPOINTS_LOCAL @ _rot(GOAL_POSE[2]).T + GOAL_POSE[:2]
_GOAL_GEOM = sg.MultiPolygon([sg.Polygon(GOAL_KEYPOINTS[:4]), sg.Polygon(GOAL_KEYPOINTS[4:])])


def keypoint_error(pos: np.ndarray, angle: float) -> float:
    """Mean distance (px) between the block's 8 keypoints and the goal's."""
    kp = KEYPOINTS_LOCAL @ _rot(angle).T + pos
    return float(np.linalg.norm(kp - GOAL_KEYPOINTS, axis=1).mean())


def wall_penalty(pos: np.ndarray, angle: float, margin: float = 40.0) -> float:
    """Penalty (px) for block keypoints closer than `margin` to a wall, where the agent cannot
    get behind the block. Zero at the goal (which is in the middle of the arena)."""
    kp = KEYPOINTS_LOCAL @ _rot(angle).T + pos
    gap = np.minimum(kp - 7.0, 504.0 - kp)  # distance to the inner face of each wall
    return float(np.maximum(margin - gap, 0.0).sum())


def pose_cost(pos: np.ndarray, angle: float) -> float:
    return keypoint_error(pos, angle) + 0.5 * wall_penalty(pos, angle)


def coverage(pos: np.ndarray, angle: float) -> float:
    """Fraction of the goal T covered by the block (same as PushTEnv._get_coverage)."""
    kp = KEYPOINTS_LOCAL @ _rot(angle).T + pos
    geom = sg.MultiPolygon([sg.Polygon(kp[:4]), sg.Polygon(kp[4:])])
    return _GOAL_GEOM.intersection(geom).area / _GOAL_GEOM.area


def block_clearance(points_world: np.ndarray, pos: np.ndarray, angle: float) -> np.ndarray:
    """Distance from world points (N,2) to the T block (0 inside)."""
    local = (points_world - pos) @ _rot(angle)  # world -> block frame (R^T applied on the right)
    d = np.full(len(local), np.inf)
    for x0, y0, x1, y1 in BOXES:
        dx = np.maximum(np.maximum(x0 - local[:, 0], local[:, 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - local[:, 1], local[:, 1] - y1), 0.0)
        d = np.minimum(d, np.hypot(dx, dy))
    return d


class _Sim:
    """Minimal copy of PushTEnv's pymunk world, initialised from an env state.

    A fresh space is built per rollout (cheap: 3 bodies), so no cached contact data
    leaks between candidates. Body/shape creation order matches PushTEnv._setup.
    """

    def __init__(self, state: dict):
        space = pymunk.Space()
        space.gravity = 0, 0
        space.damping = state["damping"]
        walls = [((5, 506), (5, 5)), ((5, 5), (506, 5)), ((506, 5), (506, 506)), ((5, 506), (506, 506))]
        space.add(*[pymunk.Segment(space.static_body, a, b, 2) for a, b in walls])

        agent = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        agent.position = state["agent_pos"]
        agent.velocity = state["agent_vel"]
        space.add(agent, pymunk.Circle(agent, AGENT_RADIUS))

        inertia = 2 * pymunk.moment_for_poly(1, vertices=BAR)  # add_tee uses BAR's inertia twice
        block = pymunk.Body(1, inertia)
        shapes = [pymunk.Poly(block, BAR), pymunk.Poly(block, STEM)]
        block.center_of_gravity = state["block_cog"]
        # Angle BEFORE position: pymunk keeps the CoG fixed when the angle changes, so setting
        # the angle last would move the body origin away from the copied position.
        block.angle = state["block_angle"]
        block.position = state["block_pos"]
        block.velocity = state["block_vel"]
        block.angular_velocity = state["block_angvel"]
        space.add(block, *shapes)
        self.space, self.agent, self.block = space, agent, block

    def step(self, action) -> None:
        """One env step: identical PD control + physics loop as PushTEnv.step."""
        action = Vec2d(float(action[0]), float(action[1]))
        agent = self.agent
        for _ in range(N_SUBSTEPS):
            acc = K_P * (action - agent.position) + K_V * (Vec2d(0, 0) - agent.velocity)
            agent.velocity += acc * DT
            self.space.step(DT)

    def block_pose(self) -> tuple[np.ndarray, float]:
        return np.array(self.block.position), float(self.block.angle)


def get_state(uenv) -> dict:
    """Snapshot of the dynamic state of a gym_pusht PushTEnv (unwrapped)."""
    return {
        "agent_pos": tuple(uenv.agent.position),
        "agent_vel": tuple(uenv.agent.velocity),
        "block_pos": tuple(uenv.block.position),
        "block_angle": float(uenv.block.angle),
        "block_vel": tuple(uenv.block.velocity),
        "block_angvel": float(uenv.block.angular_velocity),
        "block_cog": tuple(uenv.block.center_of_gravity),
        "damping": float(uenv.space.damping),
    }


class PushTPlannerExpert:
    """Sampling planner over push primitives for gym_pusht PushT.

    Args:
        rng: numpy Generator used for candidate sampling and for the random choice among the
            best candidates (multimodal demonstrations).
        n_candidates: candidates simulated per decision.
        top_k, tie_tol: pick uniformly among the best `top_k` candidates that achieve at least
            (1 - tie_tol) of the best candidate's cost reduction.
    """

    def __init__(
        self,
        rng: np.random.Generator,
        n_candidates: int = 48,
        top_k: int = PUSHT_TOP_K,
        tie_tol: float = 0.3,
        approach_speed: float = 30.0,  # px per env step while travelling
        push_speed: float = 10.0,  # px per env step while pushing
        time_cost: float = 0.05,  # cost (px of keypoint error) per env step used
    ):
        self.rng = rng
        self.n_candidates = n_candidates
        self.top_k = top_k
        self.tie_tol = tie_tol
        self.approach_speed = approach_speed
        self.push_speed = push_speed
        self.time_cost = time_cost
        self.reset()

    def reset(self) -> None:
        self._plan: list[np.ndarray] = []  # queued actions
        self._expected: list[tuple[np.ndarray, float]] = []  # predicted block pose after each
        self._pending: tuple[np.ndarray, float] | None = None  # prediction for the last action

    # ------------------------------------------------------------------ public API
    def act(self, env) -> np.ndarray:
        uenv = getattr(env, "unwrapped", env)
        pos, ang = np.array(uenv.block.position), float(uenv.block.angle)
        # Replan if the plan is used up or reality diverged from the prediction
        # (also catches env resets without calling reset()).
        if self._pending is not None:
            exp_pos, exp_ang = self._pending
            if np.linalg.norm(exp_pos - pos) > 2.0 or abs(exp_ang - ang) > 0.03:
                self.reset()
        if not self._plan:
            self._replan(uenv)
        self._pending = self._expected.pop(0)
        return self._plan.pop(0).astype(np.float32)

    # ------------------------------------------------------------------ planning
    def _replan(self, uenv) -> None:
        state = get_state(uenv)
        pos, ang = np.array(state["block_pos"]), state["block_angle"]
        fine = keypoint_error(pos, ang) < 12.0  # near the goal: small slow pushes, coverage-aware cost
        cost0 = pose_cost(pos, ang) - (10.0 * coverage(pos, ang) if fine else 0.0)

        results = []
        for _ in range(3):  # extra sampling rounds only while no candidate makes progress
            for _ in range(self.n_candidates):
                actions = self._sample_primitive(state, fine)
                if actions is not None:
                    results.append(self._rollout(state, actions, fine))
            if results and min(r[0] for r in results) < cost0 - 0.5:
                break
        if not results:  # no valid primitive (should be rare): back away from the block
            agent = np.array(state["agent_pos"])
            away = agent - (pos + _rot(ang) @ T_COG_LOCAL)
            target = np.clip(agent + 20 * away / (np.linalg.norm(away) + 1e-6), ARENA_LO, ARENA_HI)
            results = [self._rollout(state, [target], fine)]

        # Multimodality: choose at random among the best `top_k` candidates whose improvement
        # over the current cost is at least (1 - tie_tol) of the best improvement.
        results.sort(key=lambda r: r[0])
        best_gain = cost0 - results[0][0]
        pool = [r for r in results[: self.top_k] if cost0 - r[0] >= (1.0 - self.tie_tol) * best_gain]
        if best_gain <= 0:  # no progress possible: explore among the top few
            pool = results[: self.top_k]
        _, actions, poses = pool[self.rng.integers(len(pool))]
        self._plan, self._expected = list(actions), list(poses)

    def _rollout(self, state: dict, actions: list[np.ndarray], fine: bool):
        """Simulate actions; returns (cost, actions (possibly truncated), predicted poses)."""
        sim = _Sim(state)
        poses = []
        for t, a in enumerate(actions):
            sim.step(a)
            pose = sim.block_pose()
            poses.append(pose)
            # The env terminates as soon as coverage > 0.95; reward reaching it early.
            if keypoint_error(*pose) < 6.0 and coverage(*pose) > SUCCESS_COVERAGE:
                return -100.0 + self.time_cost * (t + 1), actions[: t + 1], poses
        cost = pose_cost(*poses[-1])
        if fine:  # near the goal coverage is what counts
            cost -= 10.0 * coverage(*poses[-1])
        return cost + self.time_cost * len(actions), actions, poses

    def _sample_primitive(self, state: dict, fine: bool) -> list[np.ndarray] | None:
        """Sample a push: travel to a pre-contact point, then push; returns the action list."""
        rng = self.rng
        pos, ang = np.array(state["block_pos"]), state["block_angle"]
        R = _rot(ang)
        # Contact point on the outline (edge chosen proportional to its length).
        edges = np.roll(OUTLINE, -1, axis=0) - OUTLINE
        lengths = np.linalg.norm(edges, axis=1)
        i = rng.choice(len(edges), p=lengths / lengths.sum())
        c_local = OUTLINE[i] + rng.uniform(0.02, 0.98) * edges[i]
        n_local = np.array([edges[i][1], -edges[i][0]]) / lengths[i]  # outward for CCW outline
        contact, normal = R @ c_local + pos, R @ n_local
        # Push direction: into the block, within +-35 deg of the inward normal.
        d = _rot(rng.uniform(-0.6, 0.6)) @ -normal
        if fine:
            push_len, push_speed = rng.uniform(1.0, 15.0), self.push_speed / 2
        else:
            push_len, push_speed = np.exp(rng.uniform(np.log(5.0), np.log(120.0))), self.push_speed
        # Pre-contact point: agent touching-distance back along -d, plus a small gap.
        start = contact - d * (AGENT_RADIUS + 3.0)
        if (start < ARENA_LO).any() or (start > ARENA_HI).any():
            return None
        if block_clearance(start[None], pos, ang)[0] < AGENT_RADIUS + 1.0:
            return None  # e.g. inside the concave corner of the T
        retreat = start - d * 20.0  # approach the pre-contact point along the push direction
        path = self._travel_path(np.array(state["agent_pos"]), retreat, pos, ang)
        if path is None:
            return None
        path.append(start)
        actions = self._resample(path, self.approach_speed)
        # Push phase.
        n_push = max(1, int(np.ceil(push_len / push_speed)))
        for k in range(1, n_push + 1):
            actions.append(start + d * push_len * k / n_push)
        actions.append(actions[-1])  # let the agent settle on its final target
        actions = [np.clip(a, 0.0, 512.0) for a in actions]
        return actions

    def _travel_path(self, a: np.ndarray, b: np.ndarray, pos, ang) -> list[np.ndarray] | None:
        """Collision-free polyline from a to b around the block, via a ring of waypoints."""
        clear = AGENT_RADIUS + 4.0
        if (b < ARENA_LO).any() or (b > ARENA_HI).any():
            return None
        if block_clearance(b[None], pos, ang)[0] < clear:
            return None

        def free(p, q, tol):
            n = max(2, int(np.linalg.norm(q - p) / 4.0))
            pts = p + np.linspace(0, 1, n)[:, None] * (q - p)
            return block_clearance(pts, pos, ang).min() >= tol

        # The agent may already be in contact: allow leaving, not penetrating deeper.
        tol_a = min(clear, block_clearance(a[None], pos, ang)[0] - 0.5)
        if free(a, b, tol_a):
            return [a, b]
        cog = pos + _rot(ang) @ T_COG_LOCAL
        n_ring, r_ring = 16, T_MAX_RADIUS + clear + 6.0
        th = np.arange(n_ring) * 2 * np.pi / n_ring
        ring = cog + r_ring * np.stack([np.cos(th), np.sin(th)], 1)
        valid = ((ring >= ARENA_LO) & (ring <= ARENA_HI)).all(1)
        # Dijkstra over {a, ring..., b}; ring neighbours are always mutually visible.
        nodes = [a] + list(ring) + [b]
        N = len(nodes)
        adj = {i: [] for i in range(N)}
        for j in range(n_ring):
            if not valid[j]:
                continue
            k = (j + 1) % n_ring
            if valid[k]:
                w = np.linalg.norm(ring[j] - ring[k])
                adj[j + 1].append((k + 1, w))
                adj[k + 1].append((j + 1, w))
            if free(a, ring[j], tol_a):
                adj[0].append((j + 1, np.linalg.norm(a - ring[j])))
            if free(ring[j], b, clear):
                adj[j + 1].append((N - 1, np.linalg.norm(ring[j] - b)))
        dist, prev, done = np.full(N, np.inf), [-1] * N, np.zeros(N, bool)
        dist[0] = 0.0
        for _ in range(N):
            u = int(np.argmin(np.where(done, np.inf, dist)))
            if not np.isfinite(dist[u]) or u == N - 1:
                break
            done[u] = True
            for v, w in adj[u]:
                if dist[u] + w < dist[v]:
                    dist[v], prev[v] = dist[u] + w, u
        if not np.isfinite(dist[N - 1]):
            return None
        path, u = [], N - 1
        while u != -1:
            path.append(nodes[u])
            u = prev[u]
        return path[::-1]

    @staticmethod
    def _resample(path: list[np.ndarray], step: float) -> list[np.ndarray]:
        """Targets every `step` px along the polyline (excluding its start point)."""
        out = []
        for p, q in zip(path[:-1], path[1:], strict=True):
            n = max(1, int(np.ceil(np.linalg.norm(q - p) / step)))
            out += [p + (q - p) * k / n for k in range(1, n + 1)]
        return out
