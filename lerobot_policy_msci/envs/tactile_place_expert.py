"""Scripted waypoint expert for the tactile place task (``msci/TactilePlace-v0``).

It reads privileged simulator state (the box's pose and hidden size) that the policy never sees, and
draws two things per episode, so that demos are multimodal and touch carries information:
- the target square, left (+y) or right (-y), with equal probability;
- a grasp offset along the fingers (world x), uniform in +-``max_grasp_offset``. The box then sits
  off-centre in the grasp, which shows in the tactile images, and the placement makes up for it.

Phases: above the box (opened wide), down to the grasp height, close, lift, carry over the target
(the hand's target is the target minus the box's current offset in the hand), lower until the box is
just above the table, open, and lift away. The commanded hand position moves toward each phase's goal
at ``speed``; a phase ends once the hand is within 3 mm of its goal and its hold steps are done.
"""

from __future__ import annotations

import numpy as np

from .tactile_place import CONTROL_DT, PAD_HALF_WIDTH

CARRY_Z = 0.07
RELEASE_CLEARANCE = 0.002  # the box's bottom above the table when the fingers open


class TactilePlaceExpert:
    def __init__(
        self,
        rng: np.random.Generator,
        max_grasp_offset: float = 0.012,
        speed: float = 0.2,
        senses_in_hand_offset: bool = True,
    ):
        """``senses_in_hand_offset=False`` places as if the box were centred between the fingers: what a
        policy that cannot tell where the box sits in the grasp would do (the benchmark's baseline)."""
        self.target_index = int(rng.integers(2))
        self.grasp_offset = float(rng.uniform(-max_grasp_offset, max_grasp_offset))
        self.senses_in_hand_offset = senses_in_hand_offset
        self.step_length = speed * CONTROL_DT
        self.phase = 0
        self.held = 0
        self.command: np.ndarray | None = None

    @property
    def target_side(self) -> str:
        return ("left", "right")[self.target_index]

    def _goal(self, env) -> tuple[np.ndarray, float, int]:
        """The current phase's hand goal (x, y, z), finger opening and hold steps."""
        box, _ = env.box_pose()
        half = env.box_half_size
        hand = env.hand_position()
        grasp_z = max(half[2], PAD_HALF_WIDTH + 0.001)
        wide = min(0.08, 2 * half[1] + 0.03)
        in_hand = hand[:2] - box[:2] if self.senses_in_hand_offset else np.zeros(2)
        over_target = env.targets[self.target_index] + in_hand
        phases = [
            (np.array([box[0] + self.grasp_offset, box[1], CARRY_Z]), wide, 0),  # above the box
            (np.array([box[0] + self.grasp_offset, box[1], grasp_z]), wide, 2),  # down
            (np.array([*hand[:2], grasp_z]), 0.0, 8),  # close (the fingers' force limit sets the squeeze)
            (np.array([*hand[:2], CARRY_Z]), 0.0, 0),  # lift
            (np.array([*over_target, CARRY_Z]), 0.0, 2),  # carry
            (np.array([*over_target, hand[2] - (box[2] - half[2]) + RELEASE_CLEARANCE]), 0.0, 2),  # lower
            (np.array([*hand[:2], hand[2]]), wide, 6),  # open
            (np.array([*hand[:2], CARRY_Z]), wide, 0),  # away
        ]
        return phases[min(self.phase, len(phases) - 1)]

    def act(self, env) -> np.ndarray:
        """The next action ``(x, y, z, opening)`` for the (unwrapped) env."""
        env = env.unwrapped
        hand = env.hand_position()
        if self.command is None:
            self.command = hand.copy()
        goal, opening, hold = self._goal(env)
        delta = goal - self.command
        distance = np.linalg.norm(delta)
        self.command = (
            goal if distance <= self.step_length else self.command + delta * (self.step_length / distance)
        )
        if distance <= self.step_length and np.linalg.norm(hand - goal) < 0.003:
            self.held += 1
            if self.held > hold:
                self.phase, self.held = self.phase + 1, 0
        return np.array([*self.command, opening], np.float32)
