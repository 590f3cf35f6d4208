"""Procedural street scenes: a straight street segment in a world frame (x along the street, y to the left,
z up, ground at z = 0), with every SemanticKITTI class a car meets, labelled with raw label ids.

A cross-section is drawn per side: road lanes with painted lines, an optional parking strip flush with the
road, a sidewalk with a curb (sometimes flush), then a green strip of terrain and low vegetation with trees,
fences and buildings behind. Then poles, signs, parked and moving vehicles, two-wheelers and people.

`Placement` sets how often the rare classes appear (1 = the default streets, the draws of which it leaves
unchanged). Things are placed uniformly along the street (0 to about 100 m ahead of the ego) and the light
is drawn apart from them, so a knob adds its class at every distance and in every light. How each thing
looks is sim/street.py's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from epmf_ros.sim import materials as M
from epmf_ros.sim.lighting import Lighting, draw_lighting
from epmf_ros.sim.street import Street, jitter


@dataclass(frozen=True)
class Placement:
    """Rates of the rare classes, as multiples of the default streets' (multipliers) or as chances.

    riders: bicyclists and motorcyclists in the lanes (8 % of the traffic by default) and cyclists along
    the kerb; motor_share / kerb_motor_share: the share of those on motorcycles (0.5 and 0);
    two_wheelers: parked motorcycles and bicycles (no rider); pedestrians: people on the sidewalks;
    group_chance / group_size_max: the chance a pedestrian walks with others and the largest group;
    signs: sign plates on their posts; poles: street lamps (the spacing divided by it); fences: fence lines
    in the green strips and between buildings (chances multiplied, at most 1).
    """

    riders: float = 1.0
    motor_share: float = 0.5
    kerb_motor_share: float = 0.0
    two_wheelers: float = 1.0
    pedestrians: float = 1.0
    group_chance: float = 0.3
    group_size_max: int = 3
    signs: float = 1.0
    poles: float = 1.0
    fences: float = 1.0

    def __post_init__(self) -> None:
        limits = {"riders": 10.0, "two_wheelers": 8.0, "pedestrians": 20.0, "signs": 20.0, "poles": 10.0,
                  "fences": 10.0}
        for name, top in limits.items():
            if not 0.0 <= getattr(self, name) <= top:
                raise ValueError(f"placement {name} must be in [0, {top:g}], got {getattr(self, name)}")
        if self.poles <= 0.0:
            raise ValueError("placement poles must be above 0 (it divides the street lamps' spacing)")
        if not (0.0 <= self.motor_share <= 1.0 and 0.0 <= self.kerb_motor_share <= 1.0):
            raise ValueError("placement motor_share and kerb_motor_share must be in [0, 1]")
        if not 0.0 <= self.group_chance <= 1.0 or not 2 <= self.group_size_max <= 12:
            raise ValueError("placement group_chance must be in [0, 1] and group_size_max in [2, 12]")

    @classmethod
    def rare(cls, factor: float) -> Placement:
        """Every rare class `factor` times as often; above 1, pedestrians in groups of up to 5 more often and
        half the kerb's riders on motorcycles (motorcyclists are the rarest class)."""
        if factor == 1.0:
            return cls()
        more = factor > 1
        return cls(riders=factor, two_wheelers=factor, pedestrians=factor, signs=factor, poles=factor,
                   fences=factor, group_chance=min(1.0, 0.3 * factor), group_size_max=5 if more else 3,
                   kerb_motor_share=0.5 if more else 0.0)


def _chance(base: float, factor: float) -> float:
    return min(1.0, base * factor)


@dataclass(frozen=True)
class Scene:
    vertices: np.ndarray  # V x 3 float64, world frame
    faces: np.ndarray  # F x 3 int32
    face_material: np.ndarray  # F int32
    face_label: np.ndarray  # F uint32: raw label | instance << 16
    materials: M.Materials
    marks: np.ndarray  # K x 4: painted road lines (y, half width, dash period, duty)
    lamps: np.ndarray  # L x 3: street-lamp heads (night lights)
    lighting: Lighting
    ego_y: float  # lateral position of the ego lane centre
    length: float  # the street runs from x = -50 to x = length
    velocities: np.ndarray  # V x 3 m/s: traffic moves, the rest is still

    def vertices_at(self, seconds: float) -> np.ndarray:
        return self.vertices + self.velocities * seconds if seconds else self.vertices


def generate_scene(rng: np.random.Generator, travel: float = 0.0, ego_speed: float = 0.0,
                   placement: Placement = Placement()) -> Scene:
    """A street for an ego vehicle driving from x = 0 to x = `travel` along +x at `ego_speed`; traffic in
    its lane keeps that speed, other lanes have their own; rare classes as often as `placement` says."""
    st = Street(rng, length=travel + 100.0)
    mats = st.mats
    lanes = int(rng.choice([2, 2, 2, 3, 4]))
    lane_w = rng.uniform(3.0, 3.7)
    half = lanes * lane_w / 2
    ego_lane = 0 if lanes < 4 else int(rng.integers(0, 2))
    ego_y = -half + lane_w * (ego_lane + 0.5)

    road = mats.add(M.ASPHALT, jitter(rng, (0.29, 0.29, 0.3), 0.15), (0.86, 0.86, 0.84),
                    reflectivity=st.reflect(0.1), noise=0.1)
    marks = []
    for k in range(1, lanes):
        yk = -half + k * lane_w
        centre = k == lanes // 2 and lanes % 2 == 0
        marks.append((yk, 0.07, 1.0, 1.0) if centre and rng.random() < 0.6 else (yk, 0.07, 9.0, 0.33))
    if rng.random() < 0.75:
        marks += [(-half + 0.3, 0.08, 1.0, 1.0), (half - 0.3, 0.08, 1.0, 1.0)]
    median = lanes == 4 and rng.random() < 0.6
    road_label = st.label("road")
    if median:
        mw = rng.uniform(1.2, 2.5)
        marks = [m for m in marks if abs(m[0]) > 0.5]
        st.strip(-half, -mw / 2, 0.0, road, road_label)
        st.strip(mw / 2, half, 0.0, road, road_label)
        island = mats.add(M.HATCH, jitter(rng, (0.5, 0.47, 0.38)), jitter(rng, (0.85, 0.78, 0.35), 0.05),
                          params=(rng.uniform(0.8, 1.4), 0.35), reflectivity=st.reflect(0.2))
        h = rng.uniform(0.0, 0.15)
        st.strip(-mw / 2, mw / 2, h, island, st.label("other-ground"))
        st.curb(-mw / 2, 0, h, island, st.label("other-ground"))
        st.curb(mw / 2, 0, h, island, st.label("other-ground"))
    else:
        st.strip(-half, half, 0.0, road, road_label)

    pole_mat = mats.add(M.METAL, jitter(rng, [(0.55, 0.56, 0.58), (0.16, 0.2, 0.18)][rng.integers(2)]),
                        reflectivity=st.reflect(0.3))
    bark = mats.add(M.BARK, jitter(rng, (0.32, 0.22, 0.14)), reflectivity=st.reflect(0.3))
    foliage = [mats.add(M.FOLIAGE, jitter(rng, (0.19, 0.37, 0.13), 0.15), jitter(rng, (0.36, 0.55, 0.2), 0.1),
                        reflectivity=st.reflect(0.35), noise=0.08) for _ in range(2)]
    terrain = mats.add(M.TERRAIN, jitter(rng, (0.56, 0.53, 0.3), 0.1), jitter(rng, (0.5, 0.4, 0.28), 0.1),
                       reflectivity=st.reflect(0.33), noise=0.06)
    palette = _Palette(road, road_label, terrain, foliage, bark, pole_mat)
    for side in (-1, 1):
        _side(st, side, half, palette, placement)
    _traffic(st, lanes, lane_w, half, ego_lane, ego_speed, placement)

    vertices, faces, face_material, face_label, velocities = st.mesh.build()
    return Scene(vertices, faces, face_material, face_label, mats.arrays(), np.array(marks, dtype=np.float64),
                 np.array(st.lamps, dtype=np.float64).reshape(-1, 3), draw_lighting(rng), float(ego_y), st.x1,
                 velocities)


def _segments(rng: np.random.Generator, x0: float, x1: float, lo: float, hi: float):
    """Consecutive [a, b) pieces covering [x0, x1) with lengths in [lo, hi)."""
    a = x0
    while a < x1:
        b = min(x1, a + rng.uniform(lo, hi))
        yield a, b
        a = b


@dataclass(frozen=True)
class _Palette:
    """The materials both sides of the street share (indices into the street's MaterialTable)."""

    road: int
    road_label: int
    terrain: int
    foliage: list[int]  # [trees, bushes and hedges]
    bark: int
    pole: int


@dataclass(frozen=True)
class _Side:
    """One side of the street: distances `d` from the centre line lie at y = side * d."""

    st: Street
    side: int  # -1: right (y < 0), 1: left
    place: Placement
    palette: _Palette

    def y(self, distance: float) -> float:
        return self.side * distance


@dataclass(frozen=True)
class _Walk:
    """The sidewalk (or, rural, the grass shoulder in its place) as the rest of the side sees it."""

    curb: float  # height of its top above the road (0: flush)
    width: float
    material: int
    label: int


def _side(st: Street, side: int, half: float, palette: _Palette, place: Placement) -> None:
    """One side's cross-section outwards from the road's edge at `half`: parking, sidewalk, furniture, the
    verge (green strip or forecourt) and the buildings. The draws are in this order, always."""
    s = _Side(st, side, place, palette)
    rural = st.rng.random() < 0.2  # a grass shoulder instead of parking and sidewalk
    edge = half
    if not rural and st.rng.random() < 0.6:
        edge += _parking(s, edge)
    walk = _sidewalk(s, edge, rural)
    _furniture(s, edge, walk, rural)
    facade, urban = _verge(s, edge + walk.width, walk, rural)
    _buildings(s, facade, walk.curb, urban)


def _parking(s: _Side, edge: float) -> float:
    """A parking strip from `edge` outwards, interrupted by road, with vehicles parked on it; its width."""
    st, rng = s.st, s.st.rng
    width = rng.uniform(2.0, 2.6)
    lot = st.mats.add(M.PARKING, jitter(rng, (0.56, 0.36, 0.30), 0.08), (0.86, 0.86, 0.84),
                      params=(rng.uniform(0.15, 0.25), rng.uniform(5.5, 6.5), rng.uniform(0, 6), s.y(edge),
                              0.06),
                      reflectivity=st.reflect(0.12), noise=0.08)
    parking_label = st.label("parking")
    parked: list[tuple[float, float]] = []
    for a, b in _segments(rng, st.x0, st.x1, 12, 45):
        if rng.random() < 0.8:
            st.strip(s.y(edge), s.y(edge + width), 0.0, lot, parking_label, a, b)
            parked.append((a, b))
        else:
            st.strip(s.y(edge), s.y(edge + width), 0.0, s.palette.road, s.palette.road_label, a, b)
    for a, b in parked:
        _park(s, a, b, s.y(edge + width / 2))
    return width


def _park(s: _Side, a: float, b: float, yc: float) -> None:
    """Parked along [a, b): car, motorcycle, truck, other-vehicle, then a gap; the motorcycles' share grows
    by `extra` (Placement.two_wheelers)."""
    st, rng = s.st, s.st.rng
    extra = 0.04 * (s.place.two_wheelers - 1.0)
    x = a + rng.uniform(0.5, 3.0)
    while x < b - 3:
        r = rng.random()
        yaw = (0.0 if s.side < 0 else np.pi) + rng.normal(0, 0.03)
        if r < 0.5:
            st.car(x + 2.3, yc, yaw)
        elif r < 0.54 + extra:
            st.two_wheeler(x + 1, yc, yaw + rng.normal(0, 0.3), motor=True, rider=False)
        elif r < 0.555 + extra:
            st.big_vehicle(x + 3.5, yc, yaw, "truck")
        elif r < 0.57 + extra:
            st.big_vehicle(x + 3.5, yc, yaw, "other-vehicle")
        x += rng.uniform(5.2, 9.0) if r < 0.9 else rng.uniform(8, 20)


def _sidewalk(s: _Side, edge: float, rural: bool) -> _Walk:
    """The sidewalk from `edge` outwards with its curb (sometimes flush), or, rural, terrain."""
    st, rng, mats = s.st, s.st.rng, s.st.mats
    curb = 0.0 if rural or rng.random() < 0.3 else rng.uniform(0.08, 0.17)
    sw = rng.uniform(1.8, 4.5)
    walk = mats.add(M.PAVERS,
                    jitter(rng, [(0.66, 0.64, 0.6), (0.7, 0.63, 0.52), (0.6, 0.62, 0.64)][rng.integers(3)],
                           0.08),
                    None, params=(rng.uniform(0.3, 0.6), 0.06),
                    reflectivity=st.reflect(0.15), noise=0.06)
    mats.color_b[walk] = tuple(np.array(mats.color_a[walk]) * 0.65)
    walk_label = st.label("sidewalk")
    if rural:
        st.terrain(s.y(edge), s.y(edge + sw), 0.0, s.palette.terrain, cell=2.5)
    else:
        st.strip(s.y(edge), s.y(edge + sw), curb, walk, walk_label)
    if curb > 0:
        st.curb(s.y(edge), 0.0, curb, walk, walk_label)
    return _Walk(curb, sw, walk, walk_label)


def _furniture(s: _Side, edge: float, walk: _Walk, rural: bool) -> None:
    """On the sidewalk: street lamps and signs near the curb, people, parked bicycles."""
    st, rng, place, curb = s.st, s.st.rng, s.place, walk.curb
    x = st.x0 + rng.uniform(0, 15)
    while x < st.x1:
        st.lamp(x, s.y(edge + 0.4), curb, s.side, s.palette.pole)
        x += rng.uniform(18 / place.poles, 35 / place.poles)
    for _ in range(rng.poisson(2.5 * place.signs)):
        st.sign(rng.uniform(st.x0, st.x1), s.y(edge + rng.uniform(0.3, 0.8)), curb)
    for _ in range(rng.poisson((0.3 if rural else 2.0) * place.pedestrians)):
        x = rng.uniform(-15, st.x1)
        for k in range(1 + (rng.random() < place.group_chance) * rng.integers(1, place.group_size_max)):
            st.person(x + k * 0.7, s.y(edge + rng.uniform(0.6, walk.width - 0.4)), rng.uniform(0, 2 * np.pi))
    for _ in range(rng.poisson(0.8 * place.two_wheelers)):
        st.two_wheeler(rng.uniform(-15, st.x1), s.y(edge + walk.width - 0.5),
                       rng.uniform(-0.3, 0.3) + np.pi / 2 * (rng.random() < 0.5), motor=False, rider=False)


def _verge(s: _Side, inner: float, walk: _Walk, rural: bool) -> tuple[float, bool]:
    """A row of trees at the back of the sidewalk (ending at `inner`), then a paved forecourt (urban) or a
    green strip up to the facades; returns (the facades' distance from the centre line, urban)."""
    st, rng = s.st, s.st.rng
    urban = not rural and rng.random() < 0.25
    trees = rng.random() < (0.5 if urban else 0.85)
    if trees:
        x = st.x0 + rng.uniform(0, 8)
        spacing = rng.uniform(6, 12)
        while x < st.x1:
            st.tree(x, s.y(inner - rng.uniform(0.5, 1.0)), walk.curb, s.palette.foliage[0], s.palette.bark)
            x += spacing * rng.uniform(0.8, 1.2)
    if urban:
        facade = inner + rng.uniform(0, 0.8)
        st.strip(s.y(inner), s.y(facade), walk.curb, walk.material, walk.label)
        return facade, urban
    return _green_strip(s, inner, walk.curb), urban


def _green_strip(s: _Side, inner: float, curb: float) -> float:
    """Terrain from `inner` to the facades, crossed by gravel paths, with bushes, hedges, fences and trees;
    returns the facades' distance from the centre line."""
    st, rng, place, foliage = s.st, s.st.rng, s.place, s.palette.foliage
    green = rng.uniform(3, 18)
    facade = inner + green
    st.terrain(s.y(inner), s.y(facade), curb, s.palette.terrain, cell=2.5)
    # other-ground: gravel paths and driveways crossing the green strip
    for _ in range(rng.poisson(0.8)):
        gravel = st.mats.add(M.HATCH, jitter(rng, (0.62, 0.56, 0.45)), jitter(rng, (0.52, 0.47, 0.38)),
                             params=(rng.uniform(0.6, 1.2), rng.uniform(0.0, 0.3)),
                             reflectivity=st.reflect(0.2), noise=0.15)
        a = rng.uniform(st.x0, st.x1)
        st.strip(s.y(inner), s.y(facade), curb + 0.13, gravel, st.label("other-ground"), a,
                 a + rng.uniform(3, 8))
    for _ in range(rng.poisson(green * 2.5)):
        st.bush(rng.uniform(st.x0, st.x1), s.y(inner + rng.uniform(0.5, green)), curb, foliage[1],
                low=rng.random() < 0.5)
    if rng.random() < 0.35:  # a hedge along the back of the sidewalk, with gaps
        for a, b in _segments(rng, st.x0, st.x1, 6, 25):
            if rng.random() < 0.7:
                st.hedge(a, b, s.y(inner + 0.6), curb, foliage[1])
    if rng.random() < _chance(0.5, place.fences):
        fy = inner + rng.uniform(0.3, green * 0.5)
        for a, b in _segments(rng, st.x0, st.x1, 8, 30):
            if rng.random() < _chance(0.5, place.fences):
                st.fence(a, b, s.y(fy), curb)
            elif rng.random() < 0.6:
                st.hedge(a, b, s.y(fy), curb, foliage[1])
    for _ in range(rng.poisson(green * 0.8)):
        st.tree(rng.uniform(st.x0, st.x1), s.y(inner + rng.uniform(1, green)), curb, foliage[0],
                s.palette.bark)
    return facade


def _buildings(s: _Side, facade: float, curb: float, urban: bool) -> None:
    """Buildings along the facade line, with gaps showing fences or yards, and terrain behind."""
    st, rng = s.st, s.st.rng
    for a, b in _segments(rng, st.x0, st.x1, 8, 28):
        if rng.random() < (0.85 if urban else 0.6):
            st.building(a, b - (rng.uniform(0.5, 6) if rng.random() < 0.3 else 0.0), s.y(facade), s.side,
                        curb)
        elif rng.random() < _chance(0.4, s.place.fences):
            st.fence(a, b, s.y(facade), curb)
        else:  # a yard with trees
            for _ in range(rng.integers(1, 4)):
                st.tree(rng.uniform(a, b), s.y(facade + rng.uniform(1, 8)), curb, s.palette.foliage[0],
                        s.palette.bark)
    st.terrain(s.y(facade), s.y(facade + 50), curb, s.palette.terrain, cell=8.0)


def _traffic(st: Street, lanes: int, lane_w: float, half: float, ego_lane: int, ego_speed: float,
             place: Placement) -> None:
    """Vehicles in the lanes; one speed per lane (no one runs into anyone), oncoming lanes towards -x."""
    rng = st.rng
    extra = 0.08 * (place.riders - 1.0)  # the two-wheelers' share (8 %) grows at the cars' expense
    for lane in range(lanes):
        yc = -half + lane_w * (lane + 0.5)
        oncoming = lane >= lanes / 2
        speed = ego_speed if lane == ego_lane else (0.0 if rng.random() < 0.25 else rng.uniform(3, 14))
        st.mesh.velocity = (-speed if oncoming else speed, 0.0, 0.0)
        x = rng.uniform(-45, -10)
        while x < st.x1 - 5:
            gap = rng.uniform(15, 80)
            if lane == ego_lane and -10 < x < 10:
                x += gap
                continue
            yaw = (np.pi if oncoming else 0.0) + rng.normal(0, 0.02)
            r = rng.random()
            if r < 0.85 - extra:
                st.car(x, yc + rng.normal(0, 0.2), yaw)
            elif r < 0.89 - extra:
                st.big_vehicle(x, yc, yaw, "truck")
            elif r < 0.92 - extra:
                st.big_vehicle(x, yc, yaw, "other-vehicle")
            else:
                motor = rng.random() < place.motor_share
                st.two_wheeler(x, yc + (0 if motor else (-1 if not oncoming else 1) * lane_w * 0.35), yaw,
                               motor=motor, rider=True)
            x += gap + 5
    for side in (-1, 1):  # cyclists along the kerb, slower than the traffic
        for _ in range(rng.poisson(0.6 * place.riders)):
            speed = rng.uniform(3, 7)
            st.mesh.velocity = (speed * -side, 0.0, 0.0)
            motor = place.kerb_motor_share > 0 and rng.random() < place.kerb_motor_share  # no draw by default
            st.two_wheeler(rng.uniform(-30, st.x1 - 10), side * (half - 0.45), np.pi * (side > 0),
                           motor=motor, rider=True)
    st.mesh.velocity = (0.0, 0.0, 0.0)
