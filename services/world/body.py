"""The manipulator's metal as the radio sees it: scatterers on the chassis, the arm and the
gripper, the chassis as an opaque box, and what metal does to a tag near it.

Geometry (base frame: x forward, z up; hand frame: origin between the fingers, x along the
hand's heading), following the base tags' height ``tag_z`` (catalog robots put them on top of
the base):

- **chassis**: the footprint (0.58 × 0.38 m for the youBot) from ``CHASSIS_BOTTOM`` up to the top
  plate ``PLATE_BELOW_TAGS`` under the base tags; point scatterers at most λ/4 apart along the
  four top edges and on a grid at most λ/2 apart over the top plate; the box itself shadows
  (:class:`rfcompass.world.room.Box`);
- **arm**: a polyline from the arm mount up to the shoulder, an elbow, a wrist above the hand and
  down to the palm (``ARM_HEIGHTS``), three scatterers per link;
- **gripper**: a palm plate (three points) over two fingers (two points each) at the catalog
  aperture, pads ``PAD_THICKNESS`` thick.

Radar cross sections (chosen from the size of each piece, so that the points of one piece summed
in phase give the piece's specular return): a flat plate of area ``A`` has ``4 pi A^2 / lambda^2``
(physical optics), so each of its ``n`` points gets ``4 pi (A/n)^2 / lambda^2``; a straight edge
of length ``l`` has ``l^2 / pi`` per segment (its broadside edge diffraction); a cylinder of
radius ``a`` and length ``L`` has ``2 pi a L^2 / lambda`` broadside, each of its ``n`` points that
of a piece ``L/n`` long. Reflection phase π (metal). Sources: Knott, Shaeffer & Tuley, *Radar
Cross Section* (2nd ed., 1993), ch. 5-6 (plate, cylinder and edge formulas).

Near metal (:func:`detuning_db`, :func:`shift_weight`): a tag ``s`` metres from metal loses
``contact_db * exp(-s / length)`` of gain (its antenna detuned and loaded by the metal) and its
phase centre moves by a per-tag vector (0.5-2 cm) weighed by ``exp(-s / length)``; base and hand
tags sit at a fixed stand-off on their mounting, part tags are as near as the gripper comes.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..core.frames import Rigid2, concat
from .room import Box, Scatterer

C = 299_792_458.0
LAMBDA = C / 915e6  # the band's centre; the body's point spacing and RCS are taken there
PLATE_BELOW_TAGS = 0.03  # top plate this far under the base tags, metres
CHASSIS_BOTTOM = 0.03  # ground clearance, metres
ARM_RADIUS = 0.04  # arm links as cylinders of this radius, metres
# arm polyline heights (mount, shoulder, elbow, wrist, palm) and the elbow's place between mount and hand
ARM_HEIGHTS = (0.16, 0.31, 0.42, 0.30, 0.14)
ELBOW_AT = 0.45
PALM_SIZE = (0.06, 0.10)  # along the hand's x and y, metres
PALM_Z = 0.14
FINGER_Z = (0.02, 0.11)  # a finger's bottom and top (pads at the bottom), metres
FINGER_POINTS_Z = (0.035, 0.075)
FINGER_RADIUS = 0.01
PAD_LENGTH, PAD_THICKNESS = 0.02, 0.01  # pads along the hand's x, and across it, metres
# stand-off of a mounted tag from the metal under it (mean, std), metres: base tags on a spacer
# over the top plate, hand tags on the fingers
BASE_STANDOFF = (0.03, 0.005)
HAND_STANDOFF = (0.015, 0.003)


@dataclass(frozen=True)
class BodyModel:
    """The manipulator's metal for a given pose.

    Parameters
    ----------
    footprint : (float, float)
        Chassis length (x) and width (y), metres.
    tag_z : float
        Height of the base tags, metres (the top plate is ``PLATE_BELOW_TAGS`` under it).
    arm_mount : (float, float)
        Shoulder in the base frame, metres.
    aperture : float
        Gripper opening tip to tip, metres.
    shadow_loss_db : float
        Diffraction loss of a ray crossing the chassis, dB.
    """

    footprint: tuple[float, float] = (0.58, 0.38)
    tag_z: float = 0.12
    arm_mount: tuple[float, float] = (0.15, 0.0)
    aperture: float = 0.075
    shadow_loss_db: float = 18.0

    @property
    def plate_z(self) -> float:
        return self.tag_z - PLATE_BELOW_TAGS

    def chassis(self, base2world: Rigid2) -> Box:
        """The chassis as an opaque box in the room."""
        return Box((base2world.x, base2world.y, 0.5 * (CHASSIS_BOTTOM + self.plate_z)),
                   (self.footprint[0], self.footprint[1], self.plate_z - CHASSIS_BOTTOM), base2world.yaw,
                   self.shadow_loss_db, "chassis")

    def base_points(self) -> list[tuple[np.ndarray, float, str]]:
        """Chassis scatterers in the base frame: (xyz, rcs, name)."""
        ln, wd = self.footprint
        z = self.plate_z
        out = []
        for axis, (length, across) in enumerate(((ln, wd), (wd, ln))):
            n = math.ceil(length / (LAMBDA / 4))
            seg = length / n
            for side in (-1.0, 1.0):
                for k in range(n):
                    a = -0.5 * length + (k + 0.5) * seg
                    xy = (a, side * across / 2) if axis == 0 else (side * across / 2, a)
                    out.append((np.array([*xy, z]), seg**2 / math.pi, f"chassis_edge_{axis}{int(side)}_{k}"))
        nx, ny = math.ceil(ln / (LAMBDA / 2)), math.ceil(wd / (LAMBDA / 2))
        cell = (ln / nx) * (wd / ny)
        for i in range(nx):
            for j in range(ny):
                xy = (-0.5 * ln + (i + 0.5) * ln / nx, -0.5 * wd + (j + 0.5) * wd / ny)
                out.append((np.array([*xy, z]), 4 * math.pi * cell**2 / LAMBDA**2, f"chassis_plate_{i}_{j}"))
        return out

    def arm_points(self, hand2base: Rigid2) -> list[tuple[np.ndarray, float, str]]:
        """Arm scatterers in the base frame, three per link of the polyline mount → palm."""
        m = np.array(self.arm_mount, float)
        h = np.array([hand2base.x, hand2base.y])
        xy = [m, m, m + ELBOW_AT * (h - m), h, h]
        joints = [np.array([*p, z]) for p, z in zip(xy, ARM_HEIGHTS, strict=True)]
        out = []
        for k, (a, b) in enumerate(itertools.pairwise(joints)):
            piece = float(np.linalg.norm(b - a)) / 3
            for f in (1 / 6, 1 / 2, 5 / 6):
                out.append((a + f * (b - a), 2 * math.pi * ARM_RADIUS * piece**2 / LAMBDA, f"arm_link{k}"))
        return out

    def finger_y(self) -> float:
        """Centre line of each finger pad, |y| in the hand frame."""
        return 0.5 * self.aperture + 0.5 * PAD_THICKNESS

    def gripper_points(self) -> list[tuple[np.ndarray, float, str]]:
        """Gripper scatterers in the hand frame: palm (3) and fingers (2 each)."""
        px, py = PALM_SIZE
        palm = 4 * math.pi * (px * py / 3) ** 2 / LAMBDA**2
        out = [(np.array([0.0, y, PALM_Z]), palm, "palm") for y in (-py / 3, 0.0, py / 3)]
        piece = (FINGER_Z[1] - FINGER_Z[0]) / len(FINGER_POINTS_Z)
        finger = 2 * math.pi * FINGER_RADIUS * piece**2 / LAMBDA
        for side in (-1.0, 1.0):
            out += [(np.array([0.0, side * self.finger_y(), z]), finger, "finger") for z in FINGER_POINTS_Z]
        return out

    def scatterers(self, base2world: Rigid2, hand2base: Rigid2) -> list[Scatterer]:
        """Every body scatterer in the room (the arm and the gripper follow ``hand2base``)."""
        hand2world = concat(hand2base, base2world)
        out = []
        for pts, tf in ((self.base_points() + self.arm_points(hand2base), base2world),
                        (self.gripper_points(), hand2world)):
            for p, rcs, name in pts:
                xy = tf.apply(p[:2])
                out.append(Scatterer((float(xy[0]), float(xy[1]), float(p[2])), float(rcs), math.pi, name))
        return out

    def gripper_distance(self, hand2world: Rigid2, xyz: np.ndarray) -> np.ndarray:
        """Distance from points (N, 3) in the room to the gripper's metal (palm plate, finger bars), metres."""
        q = np.atleast_2d(np.asarray(xyz, float))
        local = hand2world.inverse().apply(q[:, :2])
        z = q[:, 2]
        px, py = 0.5 * PALM_SIZE[0], 0.5 * PALM_SIZE[1]
        palm = np.sqrt(np.maximum(np.abs(local[:, 0]) - px, 0) ** 2 + np.maximum(np.abs(local[:, 1]) - py, 0) ** 2
                       + (z - PALM_Z) ** 2)
        dz = np.maximum(np.maximum(FINGER_Z[0] - z, z - FINGER_Z[1]), 0.0)
        fingers = [np.sqrt(np.maximum(np.abs(local[:, 0]) - 0.5 * PAD_LENGTH, 0) ** 2
                           + np.maximum(np.abs(local[:, 1] - side * self.finger_y()) - 0.5 * PAD_THICKNESS, 0) ** 2
                           + dz**2) for side in (-1.0, 1.0)]
        return np.minimum(palm, np.minimum(*fingers))


def detuning_db(standoff: np.ndarray, contact_db: float, length: float) -> np.ndarray:
    """Gain lost by a tag ``standoff`` metres from metal, dB (``contact_db`` at contact, e-folding ``length``)."""
    return contact_db * np.exp(-np.maximum(np.asarray(standoff, float), 0.0) / length)


def shift_weight(standoff: np.ndarray, length: float) -> np.ndarray:
    """How much of its phase-centre shift a tag ``standoff`` metres from metal shows (1 at contact)."""
    return np.exp(-np.maximum(np.asarray(standoff, float), 0.0) / length)
