"""Which of the world's non-ideal effects are on, and how large they are.

A real reader, real tags and a real robot differ from the closed forms the estimators are built
on. :class:`Realism` lists those differences as switches, each with its magnitudes, all on by
default; :meth:`Realism.ideal` turns every one off (one fixed 920 MHz channel, one constant
phase per tag, uniform singulation without collisions, tags exactly at their catalog positions,
no body scatterers, an exact hand, grasps decided by :class:`rfcompass.grasp.model.GraspModel`),
for tests against closed forms. Physics, magnitudes and sources: ``docs/sensing.md`` §1.

The reader's own effects (π ambiguity, hopping) are also fields of
:class:`rfcompass.world.reader.ReaderConfig`, which describes one reader; an effect is on when
both the reader config and the realism say so (:meth:`Realism.reader`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass

from ..core.errors import InputError

# Stream numbers of the world's random draws, one per effect (np.random.default_rng([seed, k])),
# so that switching one effect off does not redraw the others.
STREAM_PI = 101
STREAM_CHANNEL = 102
STREAM_TAG_PHASE = 103
STREAM_SLOTS = 105
STREAM_PLACEMENT = 107
STREAM_BODY = 109
STREAM_HAND = 111
STREAM_CONTACT = 113

# the entries that name one of a few choices, and those choices
CHOICES = {"robot_tags": ("on_metal", "inlay")}


@dataclass(frozen=True)
class Realism:
    """The world's non-ideal effects (docs/sensing.md §1); every switch on by default.

    Parameters
    ----------
    pi_ambiguity : bool
        Each read's reported phase is the true one or that + π, independently with probability
        1/2, as an Impinj reader may report it.
    hopping : bool
        The reader may hop (FCC plan) when its config asks for it; off: one fixed channel.
    tag_phase : bool
        Each tag's phase offset depends on the channel and on the direction of the antenna:
        ``phi0 + 2 pi tau (f - f0) + e_(tag, channel) + a(direction)``
        (:mod:`rfcompass.world.tags`); off: one constant ``phi0`` per tag.
    tag_delay_sigma : float
        Std of the group delay ``tau`` over tags (spread of the inlays' resonance), seconds.
    tag_channel_sigma : float
        Std of the per-(tag, channel) jitter ``e``, radians.
    tag_aspect_peak : float
        Peak of each tag's aspect term ``a`` (a second-order Fourier series in the azimuth of the
        antenna seen from the tag, in the tag's frame), radians.
    tag_pattern : bool
        Tags radiate as horizontal half-wave dipoles along their axis (x of their body's frame
        unless the catalog gives ``axis_yaw``); off: isotropic.
    tag_null_depth_db : float
        How far below the broadside field the dipole's null along its axis stays, dB.
    collisions : bool
        Gen2 inventory rounds (Q algorithm): replies in the same slot collide
        (``ReaderConfig.singulation = "gen2"``); off: every slot reads one tag in view.
    capture : bool
        Of colliding replies the strongest is read when ``ReaderConfig.capture_db`` above the others.
    placement : bool
        Every tag sits off its catalog position (fixed per scene, unknown to the catalog).
    placement_sigma : float
        Std of the offset per horizontal axis of the body's frame, metres.
    placement_height : float
        Half-width of the uniform height offset, metres.
    placement_yaw_sigma : float
        Std of the tag's turn about z (its axis), radians.
    body_scatterers : bool
        The manipulator's metal scatters: chassis edges and top plate, arm links, gripper
        (:mod:`rfcompass.world.body`), moving with the base and the hand.
    shadowing : bool
        A ray that crosses the chassis is ``shadow_loss_db`` weaker (diffraction round it).
    shadow_loss_db : float
        dB.
    near_metal : bool
        Tags near metal (base tags on the chassis, hand tags on the gripper, part tags when the
        gripper comes near) lose gain with their stand-off and their phase centre moves.
    detune_contact_db, detune_length : float
        Gain loss ``detune_contact_db * exp(-standoff / detune_length)`` (dB, metres).
    centre_shift_min, centre_shift_max : float
        Range of the per-tag phase-centre shift at its mounting (uniform), metres.
    robot_tags : str
        What the robot's own tags (base and hand) are: ``on_metal``, tags made to be mounted on metal
        (their ground plane built in: they do not detune, but are ``on_metal_loss_db`` less sensitive
        than an inlay in free air; their phase centre shifts as an inlay's does), or ``inlay``, the
        same dipole inlays as the parts', detuned by the metal under them. Part tags are inlays.
    on_metal_loss_db : float
        Gain an on-metal tag lacks against a free-air inlay, dB.
    hand_repeatability : bool
        The hand lands off every commanded pose (``hand_sigma`` per axis, ``hand_yaw_sigma``); the
        arm state the world reports is the command (what the joint encoders say).
    hand_sigma, hand_yaw_sigma : float
        Metres, radians.
    contact_grasp : bool
        The world runner decides a grasp by the contact geometry of the finger pads and the part's
        true footprint (:mod:`rfcompass.world.contact`); off: by :class:`rfcompass.grasp.model.GraspModel`
        (the grasp service's own model) with the true poses.
    """

    pi_ambiguity: bool = True
    hopping: bool = True
    tag_phase: bool = True
    tag_delay_sigma: float = 0.5e-9
    tag_channel_sigma: float = 0.1
    tag_aspect_peak: float = 0.2
    tag_pattern: bool = True
    tag_null_depth_db: float = 20.0
    collisions: bool = True
    capture: bool = True
    placement: bool = True
    placement_sigma: float = 0.003
    placement_height: float = 0.001
    placement_yaw_sigma: float = math.radians(2.0)
    body_scatterers: bool = True
    shadowing: bool = True
    shadow_loss_db: float = 18.0
    near_metal: bool = True
    detune_contact_db: float = 15.0
    detune_length: float = 0.025
    centre_shift_min: float = 0.005
    centre_shift_max: float = 0.02
    robot_tags: str = "inlay"
    on_metal_loss_db: float = 6.0
    hand_repeatability: bool = True
    hand_sigma: float = 0.002
    hand_yaw_sigma: float = math.radians(0.2)
    contact_grasp: bool = True

    @classmethod
    def ideal(cls) -> Realism:
        """Every effect off: the world of the closed forms."""
        return cls(**{f.name: False for f in dataclasses.fields(cls) if f.type in ("bool", bool)})

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: Mapping | None, base: Realism | None = None) -> Realism:
        """``base`` (default: all on) with the entries of ``d`` replaced; unknown keys or wrong
        types raise :class:`InputError` naming the entry."""
        base = base or cls()
        if d is None:
            return base
        if not isinstance(d, Mapping):
            raise InputError(f"realism is a table of effect settings, got {d!r}")
        fields = {f.name: f for f in dataclasses.fields(cls)}
        out = {}
        for k, v in d.items():
            if k not in fields:
                raise InputError(f"realism: unknown entry {k!r}; known: {', '.join(fields)}")
            want_bool = fields[k].type in ("bool", bool)
            if k in CHOICES:
                if v not in CHOICES[k]:
                    raise InputError(f"realism.{k} is one of {', '.join(CHOICES[k])}, got {v!r}")
            elif want_bool and not isinstance(v, bool):
                raise InputError(f"realism.{k} is true or false, got {v!r}")
            elif not want_bool:
                if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) or v < 0:
                    raise InputError(f"realism.{k} is a number >= 0, got {v!r}")
                v = float(v)
            out[k] = v
        return dataclasses.replace(base, **out)

    def reader(self, config):
        """The reader config with the reader effects this realism turns off switched off."""
        return dataclasses.replace(config, pi_ambiguity=config.pi_ambiguity and self.pi_ambiguity,
                                   hopping=config.hopping and self.hopping,
                                   singulation=config.singulation if self.collisions else "uniform",
                                   capture_db=config.capture_db if self.capture else math.inf)
