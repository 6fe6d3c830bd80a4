"""A world as an SDF file, so Gazebo (and Aerostack2 set-ups built on it) load the same forest.

``python -m sim_hil world --format sdf --out forest.sdf`` writes it. The file holds one
``<world>`` with:

* ``ground``: a static ground plane at z = 0 (the world's ground: the start is
  ``start_height_m`` above it), three arena sides wide so a vehicle drifting past the edge still
  has ground under it; on it ``arena``, a flat square the size of the arena (visual only);
* ``pole_000`` ...: one static model per pole, a cylinder of the world's radius from
  ``pole_z_min_m`` to ``pole_z_max_m`` (the reference's 5 m poles centred at z = 0, so half
  of each is below the ground, as in the reference), collision and visual alike;
* ``start``: the start pose as a marker, a sphere with an arrow along the start yaw, visual
  only (nothing to collide with at take-off);
* ``sun``: a directional light, so the scene renders with the default GUI.

The SDF version is 1.7, which SDFormat 9 (Gazebo classic 11) and every later release read;
positions are ENU metres and yaw radians, Gazebo's own frame convention, so no conversion is
needed. Floats are written in full (``repr``), so the poles sit exactly where the JSON world
has them. The file names no plugins: gz-sim then loads its default systems.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Final

from sim_hil.world_model import World

SDF_VERSION: Final[str] = "1.7"
GROUND_SIDES: Final[float] = 3.0
"""Ground plane side, in arena sides."""
MARKER_RADIUS_M: Final[float] = 0.08
MARKER_ARROW_M: Final[float] = 0.4
_POLE_RGBA: Final[str] = "0.45 0.3 0.15 1"
_GROUND_RGBA: Final[str] = "0.35 0.45 0.3 1"
_ARENA_RGBA: Final[str] = "0.6 0.6 0.55 1"
_MARKER_RGBA: Final[str] = "0.9 0.1 0.1 1"


def _num(value: float) -> str:
    """A float in full (shortest exact repr), as SDF reads it."""
    return repr(float(value))


def _pose(x: float, y: float, z: float, yaw: float = 0.0) -> str:
    """SDF ``<pose>`` text: x y z roll pitch yaw (m, rad)."""
    return " ".join(_num(v) for v in (x, y, z, 0.0, 0.0, yaw))


def _sub(parent: ET.Element, tag: str, text: str | None = None, **attrib: str) -> ET.Element:
    element = ET.SubElement(parent, tag, attrib)
    if text is not None:
        element.text = text
    return element


def _material(parent: ET.Element, rgba: str) -> None:
    material = _sub(parent, "material")
    _sub(material, "ambient", rgba)
    _sub(material, "diffuse", rgba)


def _shape(parent: ET.Element, kind: str, **sizes: str) -> None:
    """``<geometry><KIND><size...>`` with one child element per keyword."""
    geometry = _sub(_sub(parent, "geometry"), kind)
    for key, value in sizes.items():
        _sub(geometry, key, value)


def _static_model(world: ET.Element, name: str, pose: str) -> ET.Element:
    """A static model with one link; returns the link."""
    model = _sub(world, "model", name=name)
    _sub(model, "static", "true")
    _sub(model, "pose", pose)
    return _sub(model, "link", name="link")


def _ground(world: ET.Element, side_m: float) -> None:
    link = _static_model(world, "ground", _pose(0.0, 0.0, 0.0))
    size = f"{_num(GROUND_SIDES * side_m)} {_num(GROUND_SIDES * side_m)}"
    for tag in ("collision", "visual"):
        part = _sub(link, tag, name=tag)
        _shape(part, "plane", normal="0 0 1", size=size)
        if tag == "visual":
            _material(part, _GROUND_RGBA)
    # The arena: a thin square just above the ground, to see where the forest ends.
    arena = _sub(link, "visual", name="arena")
    _sub(arena, "pose", _pose(0.0, 0.0, 0.001))
    _shape(arena, "box", size=f"{_num(side_m)} {_num(side_m)} 0.001")
    _material(arena, _ARENA_RGBA)


def _poles(world_el: ET.Element, world: World) -> None:
    z_mid = (world.pole_z_min_m + world.pole_z_max_m) / 2.0
    length = _num(world.pole_z_max_m - world.pole_z_min_m)
    radius = _num(world.pole_radius_m)
    for k, (x, y) in enumerate(world.poles_xy.tolist()):
        link = _static_model(world_el, f"pole_{k:03d}", _pose(x, y, z_mid))
        for tag in ("collision", "visual"):
            part = _sub(link, tag, name=tag)
            _shape(part, "cylinder", radius=radius, length=length)
            if tag == "visual":
                _material(part, _POLE_RGBA)


def _start_marker(world_el: ET.Element, world: World) -> None:
    s = world.start
    link = _static_model(world_el, "start", _pose(s.x, s.y, s.z, s.yaw))
    ball = _sub(link, "visual", name="position")
    _shape(ball, "sphere", radius=_num(MARKER_RADIUS_M))
    _material(ball, _MARKER_RGBA)
    arrow = _sub(link, "visual", name="heading")  # along the model's x axis: the start yaw
    _sub(arrow, "pose", _pose(MARKER_ARROW_M / 2.0, 0.0, 0.0))
    _shape(arrow, "box", size=f"{_num(MARKER_ARROW_M)} 0.03 0.03")
    _material(arrow, _MARKER_RGBA)


def _sun(world_el: ET.Element) -> None:
    light = _sub(world_el, "light", name="sun", type="directional")
    _sub(light, "cast_shadows", "true")
    _sub(light, "pose", _pose(0.0, 0.0, 10.0))
    _sub(light, "diffuse", "0.8 0.8 0.8 1")
    _sub(light, "specular", "0.2 0.2 0.2 1")
    _sub(light, "direction", "-0.5 0.1 -0.9")


def world_name(world: World) -> str:
    """The ``<world name>``: ``forest_PROFILE_DENSITY_SEED`` (``noseed`` when unknown)."""
    seed = "noseed" if world.seed is None else str(world.seed)
    return f"forest_{world.profile}_{world.density}_{seed}"


def world_to_sdf(world: World) -> str:
    """The world as an SDF document (text, ends with a newline); see the module docstring."""
    root = ET.Element("sdf", version=SDF_VERSION)
    world_el = _sub(root, "world", name=world_name(world))
    _sun(world_el)
    _ground(world_el, world.arena_side_m)
    _poles(world_el, world)
    _start_marker(world_el, world)
    ET.indent(root, space="  ")
    about = (
        f" sim_hil world: profile {world.profile}, density {world.density}, seed {world.seed}, "
        f"{world.n_poles} poles of radius {_num(world.pole_radius_m)} m, arena "
        f"{_num(world.arena_side_m)} m; written by python -m sim_hil world --format sdf "
    )
    body = ET.tostring(root, encoding="unicode")
    return f'<?xml version="1.0" ?>\n<!--{about}-->\n{body}\n'


def save_sdf(world: World, path: str | Path) -> None:
    """Write ``world_to_sdf(world)`` to ``path``."""
    Path(path).write_text(world_to_sdf(world), encoding="utf-8")
