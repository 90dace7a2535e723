"""The built-in ``palletization`` scenario: random palletization cells, simple or complex.

A cell has the robot base at the world origin, a floor slab (top at z = 0), a conveyor belt on which the boxes
arrive one by one, a pallet on which they are stacked and, in the ``complex`` kind, pillars and walls close to the
base that block the direct motions between conveyor and pallet. Everything (placements, number of boxes, their
sizes and masses, the stacking positions) is drawn from a ``numpy.random.Generator`` derived from the seed, so
the same options and seed give the same scene, byte for byte. The distributions are documented in
docs/scenes.md; the numbers live in the module constants below.

Guarantees of every generated scene (checked before it is returned, and by the property tests):

- every task pose's TCP lies at 0.45-0.85 m from the base axis and 0.15-0.90 m above the floor;
- no TCP position lies inside an obstacle, the tool column above each pose is free, and the carried box at its
  pick and place poses hits nothing (:meth:`celltool.scene.Scene.check` is empty);
- the boxes on the pallet do not overlap, lie within the pallet's top and stand on the pallet or on one box;
- ``complex`` scenes have 1-3 obstacles whose footprints come within 0.3-0.7 m of the base axis, all inside the
  shorter arc between conveyor and pallet, so the way around through the longer arc stays free;
- ``simple`` scenes have nothing but floor, conveyor and pallet.
"""

from __future__ import annotations

import math
from typing import Any, Literal

import numpy as np
from pydantic import Field

import celltool
from celltool.geometry import Box, obb_overlap
from celltool.hashing import derive_rng
from celltool.scene import (
    DEFAULT_CLEARANCE,
    CarriedBox,
    Scene,
    build_task_poses,
)

MAX_BOXES = 4  #: the paper limits the task to four boxes
#: [m] horizontal distance band of every TCP pose from the base axis.
REACH_BAND = (0.45, 0.85)
#: [m] height band of every TCP pose above the floor.
HEIGHT_BAND = (0.15, 0.90)
BOX_SIDE = (0.15, 0.40)  #: [m] range of the two horizontal sides of a box
BOX_HEIGHT = (0.10, 0.30)  #: [m] range of a box's height
BOX_MASS = (1.0, 5.0)  #: [kg] range of a box's mass
FLOOR_SIZE = (5.0, 5.0, 0.05)  #: [m] the floor slab, its top at z = 0
CONVEYOR_PICK_RADIUS = (0.55, 0.75)  #: [m] distance of the pick spot from the base axis
CONVEYOR_HEIGHT = (0.25, 0.55)  #: [m] height of the belt's top
CONVEYOR_LENGTH = (1.2, 2.0)  #: [m]
CONVEYOR_WIDTH = (0.50, 0.60)  #: [m]
CONVEYOR_END = 0.25  #: [m] belt beyond the pick spot, on the pallet's side
PALLETS = ((0.8, 0.6), (1.2, 0.8))  #: [m] pallet footprints: half pallet and Euro pallet
PALLET_HEIGHT = (0.12, 0.45)  #: [m] height of the pallet's top (pallet on a stand)
PALLET_INNER = 0.30  #: [m] minimum distance of the pallet's nearest edge from the base axis
PALLET_EXTRA = 0.15  #: [m] range added at random to that distance
ASSET_GAP = 0.15  #: [m] minimum gap between conveyor and pallet footprints
BOX_GAP = 0.04  #: [m] minimum gap between the footprints of neighbouring boxes on the pallet
PALLET_INSET = 0.02  #: [m] boxes stay this far inside the pallet's top edge
STACK_PROBABILITY = 0.3  #: chance to try stacking a box on an earlier one (when one can carry it)
AZIMUTH_GAP_SIMPLE = (60.0, 180.0)  #: [deg] azimuth difference between conveyor and pallet, simple kind
AZIMUTH_GAP_COMPLEX = (120.0, 180.0)  #: [deg] the same, complex kind (room for obstacles in between)
OBSTACLE_COUNT = (1, 3)  #: pillars and walls in a complex scene
OBSTACLE_RADIUS = (0.30, 0.70)  #: [m] band of the obstacles' nearest footprint point from the base axis
OBSTACLE_ARC = (0.15, 0.85)  #: fraction of the conveyor-to-pallet arc at which an obstacle stands
PILLAR_SECTION = (0.15, 0.30)  #: [m] side of a square pillar
PILLAR_HEIGHT = (1.4, 2.0)  #: [m]
WALL_THICKNESS = (0.08, 0.12)  #: [m]
WALL_LENGTH = (0.4, 0.8)  #: [m]
WALL_HEIGHT = (0.9, 1.6)  #: [m]
OBSTACLE_GAP = 0.10  #: [m] minimum gap between an obstacle and conveyor, pallet or any box
OBSTACLE_CANDIDATES = 256  #: candidates drawn (as one batch) for each obstacle
MAX_LAYOUTS = 2000  #: layouts tried before giving up (never reached in practice)
REDRAW_AFTER = 100  #: failed layouts after which the box sizes are drawn again


class PalletizationOptions(celltool.Options):
    """Options of the ``palletization`` scenario.

    Attributes:
        kind: "simple" (no obstacles) or "complex" (pillars and walls near the base).
        boxes: number of boxes to palletize (1-4); None draws it uniformly from 1-4.
        clearance: [m] TCP height above the top face of the box at the pick and place poses.
    """

    kind: Literal["simple", "complex"] = "simple"
    boxes: int | None = Field(default=None, ge=1, le=MAX_BOXES)
    clearance: float = Field(default=DEFAULT_CLEARANCE, ge=0.0, le=0.1)


class PalletizationScenario:
    """Random palletization cells (see the module docstring and docs/scenes.md)."""

    name = "palletization"
    version = "1"
    Options = PalletizationOptions

    def generate(self, options: PalletizationOptions, seed: int) -> Scene:
        """Draw a scene.

        Args:
            options: kind, number of boxes, clearance.
            seed: any integer; the same options and seed give the same scene.

        Returns:
            The scene; its ``generator`` field records this scenario's name, version and options.
        """
        rng = derive_rng(int(seed), self.name, self.version, options.kind)
        drawn = int(rng.integers(1, MAX_BOXES + 1))
        n = options.boxes if options.boxes is not None else drawn
        # Four boxes are always drawn: the box count leaves the sizes and masses of the first boxes alone
        # (unless they hardly fit and are drawn again).
        sides, heights, masses = _draw_boxes(rng)
        for attempt in range(MAX_LAYOUTS):
            if attempt and attempt % REDRAW_AFTER == 0:  # these boxes hardly fit: draw others
                sides, heights, masses = _draw_boxes(rng)
            sizes = [(float(sides[i, 0]), float(sides[i, 1]), float(heights[i])) for i in range(n)]
            scene = _layout(rng, options, int(seed), sizes, [float(m) for m in masses[:n]], self.version)
            if scene is not None:
                return scene
        raise RuntimeError(
            f"palletization: no valid layout in {MAX_LAYOUTS} draws for seed {seed}"
        )  # pragma: no cover


@celltool.hookimpl
def celltool_register_scenarios(register: Any) -> None:
    """Register the ``palletization`` scenario."""
    register(PalletizationScenario)


# --------------------------------------------------------------------------------------------------------------


def _draw_boxes(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sides (4, 2) [m] (long side first), heights (4,) [m] and masses (4,) [kg] of four boxes."""
    sides = np.sort(_round(rng.uniform(*BOX_SIDE, size=(MAX_BOXES, 2)), 3), axis=1)[:, ::-1]
    heights = _round(rng.uniform(*BOX_HEIGHT, size=MAX_BOXES), 3)
    masses = _round(rng.uniform(*BOX_MASS, size=MAX_BOXES), 2)
    return sides, heights, masses


def _round(x: Any, decimals: int) -> Any:
    return np.round(x, decimals)


def _unit(phi: float) -> np.ndarray:
    return np.array([math.cos(phi), math.sin(phi), 0.0])


def _pose(xy: np.ndarray, z: float, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    T = np.array([[c, -s, 0.0, xy[0]], [s, c, 0.0, xy[1]], [0.0, 0.0, 1.0, z], [0.0, 0.0, 0.0, 1.0]])
    T[T == 0.0] = 0.0
    return T


def _in_band(p: np.ndarray) -> bool:
    r = math.hypot(float(p[0]), float(p[1]))
    return REACH_BAND[0] <= r <= REACH_BAND[1] and HEIGHT_BAND[0] <= float(p[2]) <= HEIGHT_BAND[1]


def _angle_in_arc(phi: np.ndarray, start: float, signed_span: float) -> np.ndarray:
    """Whether the azimuths ``phi`` lie in the arc from ``start`` sweeping ``signed_span`` [rad]."""
    rel = np.mod((np.asarray(phi) - start) * math.copysign(1.0, signed_span), 2 * math.pi)
    return rel <= abs(signed_span)


def _layout(
    rng: np.random.Generator,
    options: PalletizationOptions,
    seed: int,
    sizes: list[tuple[float, float, float]],
    masses: list[float],
    version: str,
) -> Scene | None:
    """One attempt at a cell layout; None when a draw breaks a guarantee (the caller draws again)."""
    clearance = float(options.clearance)
    gap_range = AZIMUTH_GAP_COMPLEX if options.kind == "complex" else AZIMUTH_GAP_SIMPLE
    phi_c = float(rng.uniform(-math.pi, math.pi))
    side = 1.0 if rng.random() < 0.5 else -1.0
    delta = math.radians(float(rng.uniform(*gap_range)))
    phi_p = phi_c + side * delta

    # conveyor: the belt runs tangentially past the pick spot and away from the pallet's side
    r_pick = float(rng.uniform(*CONVEYOR_PICK_RADIUS))
    h_belt = float(_round(rng.uniform(*CONVEYOR_HEIGHT), 3))
    length = float(_round(rng.uniform(*CONVEYOR_LENGTH), 3))
    width = float(_round(rng.uniform(*CONVEYOR_WIDTH), 3))
    pick_xy = r_pick * _unit(phi_c)[:2]
    upstream = -side * np.array([-math.sin(phi_c), math.cos(phi_c)])
    yaw_c = math.atan2(upstream[1], upstream[0])
    conveyor = Box(
        name="conveyor",
        size=(length, width, h_belt),
        pose=_pose(pick_xy + (0.5 * length - CONVEYOR_END) * upstream, 0.5 * h_belt, yaw_c),
        kind="conveyor",
    )

    # pallet on a stand, long side tangential or radial
    lp, wp = PALLETS[int(rng.integers(len(PALLETS)))]
    tangential = bool(rng.random() < 0.5)
    radial_half = 0.5 * (wp if tangential else lp)
    h_pallet = float(_round(rng.uniform(*PALLET_HEIGHT), 3))
    r_pallet = PALLET_INNER + radial_half + float(rng.uniform(0.0, PALLET_EXTRA))
    yaw_p = phi_p + (0.5 * math.pi if tangential else 0.0)
    pallet = Box(
        name="pallet",
        size=(lp, wp, h_pallet),
        pose=_pose(r_pallet * _unit(phi_p)[:2], 0.5 * h_pallet, yaw_p),
        kind="pallet",
    )
    if _rect_hits(conveyor, [pallet], ASSET_GAP):
        return None

    # boxes: each waits at the pick spot, long side along the belt; stacking positions on the pallet
    boxes: list[CarriedBox] = []
    placed: list[Box] = []
    carries: list[int | None] = []  # index of the box each placed box stands on
    for i, size in enumerate(sizes):
        pick_pose = _pose(pick_xy, h_belt + 0.5 * size[2], yaw_c)
        place_pose = _place(rng, size, pallet, h_pallet, placed, carries, clearance)
        if place_pose is None:
            return None
        box = CarriedBox(
            name=f"box {i + 1}", size=size, mass=masses[i], pick_pose=pick_pose, place_pose=place_pose
        )
        boxes.append(box)
        placed.append(box.box_at("place"))
    poses = build_task_poses(boxes, clearance)
    if not all(_in_band(p.position) for p in poses):
        return None

    floor = Box(
        name="floor", size=FLOOR_SIZE, pose=_pose(np.zeros(2), -0.5 * FLOOR_SIZE[2], 0.0), kind="floor"
    )
    obstacles = [floor, conveyor, pallet]
    if options.kind == "complex":
        keep_clear = [conveyor, pallet, *placed, *(b.box_at("pick") for b in boxes)]
        blockers = _obstacles(rng, phi_c, side * delta, keep_clear)
        if not blockers:
            return None
        obstacles += blockers

    scene = Scene(
        name=f"palletization-{options.kind}-{seed}",
        kind=options.kind,
        obstacles=obstacles,
        boxes=boxes,
        poses=poses,
        clearance=clearance,
        seed=seed,
        generator={
            "scenario": "palletization",
            "version": version,
            "options": options.model_dump(mode="json"),
        },
    )
    return None if scene.check() else scene


def _place(
    rng: np.random.Generator,
    size: tuple[float, float, float],
    pallet: Box,
    h_pallet: float,
    placed: list[Box],
    carries: list[int | None],
    clearance: float,
    tries: int = 200,
) -> np.ndarray | None:
    """A stacking position on the pallet for a box of ``size``: its centre pose, or None."""
    P = np.asarray(pallet.pose)
    yaw_p = math.atan2(P[1, 0], P[0, 0])
    if rng.random() < STACK_PROBABILITY:
        T = _stack(rng, size, placed, carries, clearance)
        if T is not None:
            return T
    # a batch of candidate positions on the pallet's top, the first valid one wins
    turn = rng.random(tries) < 0.5
    u = rng.uniform(-1.0, 1.0, size=(tries, 2))
    foot = np.where(turn[:, None], [size[1], size[0]], [size[0], size[1]])  # (tries, 2) along the pallet axes
    room = 0.5 * np.asarray(pallet.size[:2]) - PALLET_INSET - 0.5 * foot
    local = u * np.maximum(room, 0.0)
    xy = P[:2, 3] + local @ P[:2, :2].T
    yaw = yaw_p + np.where(turn, 0.5 * math.pi, 0.0)
    tcp_r = np.hypot(xy[:, 0], xy[:, 1])
    tcp_z = h_pallet + size[2] + clearance
    ok = np.all(room >= 0.0, axis=1) & (tcp_r >= REACH_BAND[0]) & (tcp_r <= REACH_BAND[1])
    ok &= HEIGHT_BAND[0] <= tcp_z <= HEIGHT_BAND[1]
    if placed:
        halves = np.full((tries, 2), 0.5 * np.array(size[:2]))
        ok &= ~rects_overlap(xy, yaw, halves, *_rect_params(placed), BOX_GAP).any(axis=1)
    valid = np.flatnonzero(ok)
    if valid.size:
        i = int(valid[0])
        carries.append(None)
        return _pose(xy[i], h_pallet + 0.5 * size[2], float(yaw[i]))
    return _stack(rng, size, placed, carries, clearance)  # the first layer is full: stack if possible


def _stack(
    rng: np.random.Generator,
    size: tuple[float, float, float],
    placed: list[Box],
    carries: list[int | None],
    clearance: float,
) -> np.ndarray | None:
    """A pose centred on top of an earlier box that carries nothing yet and whose top holds the whole box
    (aligned with it or turned by 90 degrees); None when there is none within the reach band."""
    supported = {c for c in carries if c is not None}
    options = []
    for j, b in enumerate(placed):
        if j in supported:
            continue
        for turn in (False, True):
            fx, fy = (size[1], size[0]) if turn else (size[0], size[1])
            if fx <= b.size[0] and fy <= b.size[1]:
                B = np.asarray(b.pose)
                top = float(B[2, 3]) + 0.5 * b.size[2]
                yaw = math.atan2(B[1, 0], B[0, 0]) + (0.5 * math.pi if turn else 0.0)
                T = _pose(B[:2, 3], top + 0.5 * size[2], yaw)
                if _in_band(T[:3, 3] + [0.0, 0.0, 0.5 * size[2] + clearance]):
                    options.append((j, T))
    if not options:
        return None
    j, T = options[int(rng.integers(len(options)))]
    carries.append(j)
    return T


def _obstacles(
    rng: np.random.Generator, phi_c: float, signed_span: float, keep_clear: list[Box]
) -> list[Box]:
    """Pillars and walls in the shorter arc from the conveyor to the pallet; [] when the first one fails.

    Each obstacle is the first valid one of a batch of :data:`OBSTACLE_CANDIDATES` drawn candidates; an
    obstacle after the first is left out when none of its candidates is valid.
    """
    count = int(rng.integers(OBSTACLE_COUNT[0], OBSTACLE_COUNT[1] + 1))
    out: list[Box] = []
    for n in range(count):
        kind = "pillar" if n == 0 or rng.random() < 0.5 else "wall"
        centre, yaw, size = _draw_obstacles(rng, kind, phi_c, signed_span, OBSTACLE_CANDIDATES)
        half = 0.5 * size[:, :2]
        ok = (_axis_distance(centre, yaw, half) >= OBSTACLE_RADIUS[0]) & (
            _axis_distance(centre, yaw, half) <= OBSTACLE_RADIUS[1]
        )
        corners = _rect_corners(centre, yaw, half)  # (K, 4, 2)
        ok &= np.all(_angle_in_arc(np.arctan2(corners[..., 1], corners[..., 0]), phi_c, signed_span), axis=1)
        ok &= ~rects_overlap(centre, yaw, half, *_rect_params([*keep_clear, *out]), OBSTACLE_GAP).any(axis=1)
        valid = np.flatnonzero(ok)
        if not valid.size:
            if n == 0:
                return []
            continue
        i = int(valid[0])
        sx, sy, sz = (float(v) for v in size[i])
        name = f"{kind} {len(out) + 1}"
        out.append(Box(name, (sx, sy, sz), _pose(centre[i], 0.5 * sz, float(yaw[i])), "obstacle"))
    return out


def _draw_obstacles(
    rng: np.random.Generator, kind: str, phi_c: float, signed_span: float, k: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``k`` candidate pillars or walls: centres (k, 2) [m], yaws (k,) [rad], full sizes (k, 3) [m]."""
    azimuth = phi_c + signed_span * rng.uniform(*OBSTACLE_ARC, size=k)
    u = np.stack([np.cos(azimuth), np.sin(azimuth)], axis=1)
    if kind == "pillar":
        side = _round(rng.uniform(*PILLAR_SECTION, size=k), 3)
        height = _round(rng.uniform(*PILLAR_HEIGHT, size=k), 3)
        dist = rng.uniform(OBSTACLE_RADIUS[0] + 0.5 * side, OBSTACLE_RADIUS[1])
        return dist[:, None] * u, azimuth, np.stack([side, side, height], axis=1)
    thick = _round(rng.uniform(*WALL_THICKNESS, size=k), 3)
    length = _round(rng.uniform(*WALL_LENGTH, size=k), 3)
    height = _round(rng.uniform(*WALL_HEIGHT, size=k), 3)
    radial = rng.random(k) < 0.5  # radial: a fence running outwards from near the base; else tangential
    inner = rng.uniform(*OBSTACLE_RADIUS, size=k)
    dist = np.where(
        radial, inner + 0.5 * length, rng.uniform(OBSTACLE_RADIUS[0] + 0.5 * thick, OBSTACLE_RADIUS[1])
    )
    size = np.where(
        radial[:, None], np.stack([length, thick, height], 1), np.stack([thick, length, height], 1)
    )
    return dist[:, None] * u, azimuth, size


def _axis_distance(centre: np.ndarray, yaw: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(K,) distance [m] from the base axis to K rectangles (centres (K, 2), yaws (K,), half sides (K, 2))."""
    c, s = np.cos(yaw), np.sin(yaw)
    local = np.stack(
        [-(c * centre[:, 0] + s * centre[:, 1]), -(-s * centre[:, 0] + c * centre[:, 1])], axis=1
    )
    gap = np.maximum(np.abs(local) - half, 0.0)
    return np.hypot(gap[:, 0], gap[:, 1])


def _rect_corners(centre: np.ndarray, yaw: np.ndarray, half: np.ndarray) -> np.ndarray:
    """(K, 4, 2) corners of K rectangles in the xy plane."""
    signs = np.array([[1.0, 1.0], [1.0, -1.0], [-1.0, 1.0], [-1.0, -1.0]])
    local = signs[None] * half[:, None, :]  # (K, 4, 2)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    return centre[:, None, :] + np.stack(
        [c * local[..., 0] - s * local[..., 1], s * local[..., 0] + c * local[..., 1]], -1
    )


def rects_overlap(
    c1: np.ndarray,
    yaw1: np.ndarray,
    h1: np.ndarray,
    c2: np.ndarray,
    yaw2: np.ndarray,
    h2: np.ndarray,
    margin: float,
) -> np.ndarray:
    """Which pairs of rotated rectangles in the xy plane overlap, batched.

    The rectangles are the footprints of upright boxes: two footprints overlap exactly when the
    boxes, extruded over one common height, overlap, so this is :func:`celltool.geometry.obb_overlap`
    (the one separating-axis test) on those prisms.

    Args:
        c1, yaw1, h1: (N, 2) centres [m], (N,) yaws [rad], (N, 2) half sides [m] of the first rectangles.
        c2, yaw2, h2: the same, (M, ...), of the second rectangles.
        margin: [m] grows the first rectangles on every side.

    Returns:
        (N, M) bool: True where the rectangles overlap by more than 1e-9 m.
    """

    def prisms(c: np.ndarray, yaw: np.ndarray, h: np.ndarray, grow: float) -> tuple[np.ndarray, ...]:
        yaw = np.asarray(yaw, dtype=float).reshape(-1)
        cos, sin = np.cos(yaw), np.sin(yaw)
        R = np.zeros((len(yaw), 3, 3))
        R[:, 0, 0], R[:, 0, 1], R[:, 1, 0], R[:, 1, 1], R[:, 2, 2] = cos, -sin, sin, cos, 1.0
        p = np.zeros((len(yaw), 3))
        p[:, :2] = np.asarray(c, dtype=float).reshape(-1, 2)
        half = np.ones((len(yaw), 3))
        half[:, :2] = np.asarray(h, dtype=float).reshape(-1, 2) + grow
        return R, p, half

    RA, pA, hA = prisms(c1, yaw1, h1, margin)
    RB, pB, hB = prisms(c2, yaw2, h2, 0.0)
    return obb_overlap(RA[:, None], pA[:, None], hA[:, None], RB[None], pB[None], hB[None], tol=1e-9)


def _rect_params(boxes: list[Box]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    T = np.array([np.asarray(b.pose) for b in boxes])
    return T[:, :2, 3], np.arctan2(T[:, 1, 0], T[:, 0, 0]), np.array([b.half_extents[:2] for b in boxes])


def _rect_hits(box: Box, others: list[Box], margin: float) -> bool:
    """Whether the footprint of ``box`` grown by ``margin`` overlaps the footprint of any of ``others``."""
    return bool(rects_overlap(*_rect_params([box]), *_rect_params(others), margin).any())
