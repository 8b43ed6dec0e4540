"""Arena descriptions: load and validate ``envs/*.toml`` into plain Python data.

Pure Python (no jax): a spec is validated completely before any array exists, and
every error names the file, the key and what was expected, e.g.::

    envs/my_arena.toml: key 'boxes[1].center': the box reaches outside the arena [0, 1.5] x [0, 1.5]

Units are SI throughout (m, s, rad/s, W/m^2); angles are given in degrees in the
files and stored in radians here.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from ..schema import SpecError, Table


# ----------------------------------------------------------------------------
# the spec


@dataclass(frozen=True)
class Box:
    name: str
    center: tuple[float, float]  # m
    size: tuple[float, float]  # m, full side lengths
    angle: float  # rad, counter-clockwise
    reflectance: float


@dataclass(frozen=True)
class Sensor:
    name: str
    position: tuple[float, float]  # m, body frame (x forward, y left)
    angle: float  # rad, counter-clockwise from forward


@dataclass(frozen=True)
class Lookup:
    """A sensor lookup table: rows (input, raw value, relative noise std)."""

    inputs: tuple[float, ...]
    values: tuple[float, ...]
    noise: tuple[float, ...]

    @property
    def decreasing(self) -> bool:
        return self.values[-1] < self.values[0]


@dataclass(frozen=True)
class ArenaSpec:
    """A validated arena + robot description (see ``envs/webots_epuck.toml``)."""

    name: str
    description: str
    source: str  # the file it came from
    assumed: tuple[str, ...]
    size: tuple[float, float]  # m
    wall_reflectance: float
    boxes: tuple[Box, ...]
    light_position: tuple[float, float, float]  # m
    light_intensity: float
    light_ambient: float
    light_attenuation: tuple[float, float, float]
    robot_radius: float  # m
    wheel_radius: float  # m
    axle: float  # m
    max_wheel_speed: float  # rad/s
    control_period: float  # s
    substeps: int
    ir_lookup: Lookup  # input: distance from the sensor (m)
    ir_normalise_max: float
    ir_noise_scale: float
    ir_sensors: tuple[Sensor, ...]
    light_sensor: Sensor
    light_sensor_height: float  # m
    light_sensor_elevation: float  # rad
    light_lookup: Lookup  # input: irradiance (W/m^2)
    light_normalise_scale: float
    light_normalise_invert: bool
    light_noise_scale: float

    @property
    def ir_kind(self) -> str:
        """'proximity' (normalised IR high = near, the e-puck) or 'distance' (high = far)."""
        return "proximity" if self.ir_lookup.decreasing else "distance"

    @property
    def light_kind(self) -> str:
        """'brightness' (normalised L high = bright) or 'darkness' (high = dark)."""
        # the raw value falls with irradiance when the table decreases; inversion flips it
        return "brightness" if self.light_lookup.decreasing == self.light_normalise_invert else "darkness"


# ----------------------------------------------------------------------------
# finding files


def _builtin_dir():
    """The shipped ``envs/`` folder: installed as the data package ``iaes_jax.envs``; in a
    source checkout (or an editable install run from it) the repository's own folder."""
    source = Path(__file__).resolve().parents[2] / "envs"
    if source.is_dir():
        return source
    return resources.files("iaes_jax.envs")


def builtin_arenas() -> dict[str, str]:
    """Names of the arenas shipped in ``envs/`` -> their file paths."""
    out = {}
    for entry in sorted(_builtin_dir().iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".toml"):
            out[entry.name[: -len(".toml")]] = str(entry)
    return out


def resolve_arena_path(name_or_path: str | Path) -> Path:
    """A built-in arena name (``webots_epuck``) or a path to any TOML file."""
    text = str(name_or_path)
    if text.endswith(".toml") or "/" in text or Path(text).exists():
        path = Path(text)
        if not path.is_file():
            raise SpecError(f"{text}: no such arena file")
        return path
    arenas = builtin_arenas()
    if text not in arenas:
        raise SpecError(
            f"unknown arena '{text}': expected one of {', '.join(arenas)} or a path to a .toml file"
        )
    return Path(arenas[text])


def load_arena(name_or_path: str | Path) -> ArenaSpec:
    """Load and validate an arena; raises :class:`SpecError` naming file, key and expectation."""
    path = resolve_arena_path(name_or_path)
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise SpecError(f"{path}: not valid TOML: {exc}") from None
    return parse_arena(data, str(path))


def parse_lookup(table: Table, name: str, input_name: str) -> Lookup:
    """A lookup table key: rows [input, value, relative noise], inputs strictly increasing,
    values monotonic, noise >= 0."""
    value = table.raw(name)
    rows_ok = (isinstance(value, list) and len(value) >= 2 and all(
        isinstance(r, list) and len(r) == 3
        and all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in r)
        for r in value))
    if not rows_ok:
        raise table.fail(name, f"a list of at least 2 rows [{input_name}, value, relative noise std]", value)
    inputs, values, noise = (tuple(float(r[i]) for r in value) for i in range(3))
    if any(b <= a for a, b in zip(inputs, inputs[1:])):
        raise table.fail(name, f"a monotonic lookup table: {input_name} strictly increasing", list(inputs))
    steps = [b - a for a, b in zip(values, values[1:])]
    if not (all(s <= 0 for s in steps) or all(s >= 0 for s in steps)) or values[0] == values[-1]:
        raise table.fail(name, "a monotonic lookup table: values all non-increasing or all non-decreasing",
                        list(values))
    if any(v < 0 for v in noise):
        raise table.fail(name, "relative noise std >= 0 in every row", list(noise))
    if inputs[0] < 0:
        raise table.fail(name, f"{input_name} >= 0", inputs[0])
    return Lookup(inputs, values, noise)


def box_corners(center, size, angle) -> list[tuple[float, float]]:
    """Corners (m) of a rectangle of full side lengths ``size`` rotated by ``angle`` rad."""
    c, s = math.cos(angle), math.sin(angle)
    hx, hy = size[0] / 2, size[1] / 2
    return [(center[0] + c * x - s * y, center[1] + s * x + c * y)
            for x, y in ((-hx, -hy), (hx, -hy), (hx, hy), (-hx, hy))]


# ----------------------------------------------------------------------------
# the parser


def parse_arena(data: dict, file: str = "<arena>") -> ArenaSpec:
    """Validate a parsed TOML document into an :class:`ArenaSpec`."""
    top = Table(data, file)
    name = top.string("name")
    description = top.string("description", "")
    assumed_raw = top.raw("assumed", [], required=False)
    if not isinstance(assumed_raw, list) or not all(isinstance(a, str) for a in assumed_raw):
        raise top.fail("assumed", "a list of key names", assumed_raw)

    arena = top.table("arena")
    size = arena.vector("size", 2, positive=True)
    wall_reflectance = arena.number("wall_reflectance", 0.0, 1.0, lo_open=True)
    arena.done()

    boxes = []
    for box in top.tables("boxes", required=False):
        b_name = box.string("name")
        center = box.vector("center", 2)
        b_size = box.vector("size", 2, positive=True)
        angle = math.radians(box.number("angle_deg"))
        reflectance = box.number("reflectance", 0.0, 1.0, lo_open=True)
        box.done()
        corners = box_corners(center, b_size, angle)
        if any(not (0 <= x <= size[0] and 0 <= y <= size[1]) for x, y in corners):
            raise SpecError(f"{file}: key '{box.key('center')}': expected a box inside the arena "
                            f"[0, {size[0]:g}] x [0, {size[1]:g}], got corners "
                            + ", ".join(f"({x:.3f}, {y:.3f})" for x, y in corners))
        boxes.append(Box(b_name, center, b_size, angle, reflectance))

    light = top.table("light")
    light_position = light.vector("position", 3)
    if not (0 <= light_position[0] <= size[0] and 0 <= light_position[1] <= size[1]
            and light_position[2] > 0):
        raise light.fail("position", f"a point above the arena [0, {size[0]:g}] x [0, {size[1]:g}] "
                         "with height > 0", list(light_position))
    light_intensity = light.number("intensity", 0.0)
    light_ambient = light.number("ambient", 0.0)
    attenuation = light.vector("attenuation", 3)
    if min(attenuation) < 0 or max(attenuation) <= 0:
        raise light.fail("attenuation", "three numbers >= 0, not all zero", list(attenuation))
    light.done()

    robot = top.table("robot")
    radius = robot.number("radius", 0.0, lo_open=True)
    wheel_radius = robot.number("wheel_radius", 0.0, lo_open=True)
    axle = robot.number("axle", 0.0, lo_open=True)
    max_wheel_speed = robot.number("max_wheel_speed", 0.0, lo_open=True)
    robot.done()
    if 2 * radius >= min(size):
        raise SpecError(f"{file}: key 'robot.radius': expected a robot smaller than the arena, got {radius:g}")

    timing = top.table("timing")
    control_period = timing.number("control_period", 0.0, lo_open=True)
    substeps = timing.integer("substeps", 1)
    timing.done()
    step = max_wheel_speed * wheel_radius * control_period / substeps
    if step > radius / 4:
        raise SpecError(f"{file}: key 'timing.substeps': expected enough sub-steps that the robot moves at "
                        f"most radius/4 = {radius / 4:.4g} m per sub-step, got {step:.4g} m")

    ir = top.table("ir")
    ir_lookup = parse_lookup(ir, "lookup", "distance (m)")
    ir_normalise_max = ir.number("normalise_max", 0.0, lo_open=True)
    ir_noise_scale = ir.number("noise_scale", 0.0)
    sensors = []
    for sensor in ir.tables("sensors"):
        sensors.append(_sensor(sensor, radius))
    ir.done()
    if len(sensors) != 3:
        raise ir.fail("sensors", "exactly 3 IR sensors (the epitope is IR_1, IR_2, IR_3, L)", len(sensors))

    ls = top.table("light_sensor")
    light_sensor = _sensor(ls, radius, done=False)
    height = ls.number("height", 0.0)
    if height >= light_position[2]:
        raise ls.fail("height", f"a height below the light ({light_position[2]:g} m)", height)
    elevation = math.radians(ls.number("elevation_deg", -90.0, 90.0))
    light_lookup = parse_lookup(ls, "lookup", "irradiance (W/m^2)")
    light_normalise_scale = ls.number("normalise_scale", 0.0, lo_open=True)
    light_normalise_invert = ls.boolean("normalise_invert")
    light_noise_scale = ls.number("noise_scale", 0.0)
    ls.done()
    top.done()

    spec = ArenaSpec(
        name=name, description=description, source=file, assumed=tuple(assumed_raw), size=size,
        wall_reflectance=wall_reflectance, boxes=tuple(boxes), light_position=light_position,
        light_intensity=light_intensity, light_ambient=light_ambient, light_attenuation=attenuation,
        robot_radius=radius, wheel_radius=wheel_radius, axle=axle, max_wheel_speed=max_wheel_speed,
        control_period=control_period, substeps=substeps, ir_lookup=ir_lookup,
        ir_normalise_max=ir_normalise_max, ir_noise_scale=ir_noise_scale, ir_sensors=tuple(sensors),
        light_sensor=light_sensor, light_sensor_height=height, light_sensor_elevation=elevation,
        light_lookup=light_lookup, light_normalise_scale=light_normalise_scale,
        light_normalise_invert=light_normalise_invert, light_noise_scale=light_noise_scale,
    )
    _check_assumed(spec, data, file)
    return spec


def _sensor(table: Table, radius: float, done: bool = True) -> Sensor:
    name = table.string("name")
    position = table.vector("position", 2)
    if math.hypot(*position) > radius:
        raise table.fail("position", f"a point on the body (within the radius {radius:g} m)", list(position))
    angle = math.radians(table.number("angle_deg", -360.0, 360.0))
    if done:
        table.done()
    return Sensor(name, position, angle)


def _check_assumed(spec: ArenaSpec, data: dict, file: str) -> None:
    for key in spec.assumed:
        node, ok = data, True
        for part in key.split("."):
            if isinstance(node, list):  # an array of tables: the key must exist in its entries
                node = node[0] if node else {}
            if not isinstance(node, dict) or part not in node:
                ok = False
                break
            node = node[part]
        if not ok:
            raise SpecError(f"{file}: key 'assumed': expected names of keys of this file, got '{key}'")
