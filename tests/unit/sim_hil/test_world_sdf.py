"""The forest as an SDF world (issue 22, point 3): our own reading, then SDFormat's.

The SDFormat check compiles a few-line C++ program against the system's SDFormat (Debian's
``libsdformat-dev``, SDFormat 12; ``.ci/run`` installs it) that calls ``sdf::Root::Load`` and
prints its errors and every model it understood; the test wants no error and the models where
the world has them. It skips, saying so, where the headers or a compiler are missing.
"""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from sim_hil.__main__ import main
from sim_hil.world import World, world_for_seed
from sim_hil.world_sdf import world_name, world_to_sdf

CHECK_CC = r"""
#include <sdf/sdf.hh>
#include <iomanip>
#include <iostream>

int main(int argc, char **argv) {
  if (argc != 2) return 2;
  sdf::Root root;
  const sdf::Errors errors = root.Load(argv[1]);
  std::cout << std::setprecision(17) << "errors " << errors.size() << "\n";
  for (const auto &e : errors) std::cout << "error " << e.Message() << "\n";
  const sdf::World *world = root.WorldCount() == 1 ? root.WorldByIndex(0) : nullptr;
  if (!errors.empty() || world == nullptr) return 1;
  std::cout << "world " << world->Name() << " " << world->ModelCount() << "\n";
  for (uint64_t i = 0; i < world->ModelCount(); ++i) {
    const sdf::Model *m = world->ModelByIndex(i);
    const auto &p = m->RawPose();
    std::cout << "model " << m->Name() << " " << m->Static() << " " << p.Pos().X() << " "
              << p.Pos().Y() << " " << p.Pos().Z() << " " << p.Rot().Yaw();
    const sdf::Link *link = m->LinkByIndex(0);
    const sdf::Geometry *g = link->CollisionCount() ? link->CollisionByIndex(0)->Geom() : nullptr;
    if (g && g->Type() == sdf::GeometryType::CYLINDER)
      std::cout << " cylinder " << g->CylinderShape()->Radius() << " "
                << g->CylinderShape()->Length();
    else if (g && g->Type() == sdf::GeometryType::PLANE)
      std::cout << " plane";
    else
      std::cout << " visual-only";
    std::cout << "\n";
  }
  return 0;
}
"""


def _sdformat_package() -> str | None:
    """The pkg-config name of the installed SDFormat (``sdformat12``...), or None."""
    if shutil.which("pkg-config") is None:
        return None
    listed = subprocess.run(["pkg-config", "--list-all"], capture_output=True, text=True,
                            timeout=30, check=False).stdout  # fmt: skip
    names = sorted(re.findall(r"^(sdformat\d+)\s", listed, flags=re.MULTILINE))
    return names[-1] if names else None


@pytest.fixture(scope="module")
def sdf_check(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The compiled checker (once per module: compiling takes about 10 s on 2 cores)."""
    package = _sdformat_package()
    compiler = shutil.which("g++")
    if package is None or compiler is None:
        pytest.skip("SDFormat headers (Debian: apt-get install libsdformat-dev) or g++ missing")
    folder = tmp_path_factory.mktemp("sdfcheck")
    (folder / "check.cc").write_text(CHECK_CC)
    flags = subprocess.run(["pkg-config", "--cflags", "--libs", package], capture_output=True,
                           text=True, timeout=30, check=True).stdout.split()  # fmt: skip
    binary = folder / "check"
    cmd = [compiler, "-std=c++17", str(folder / "check.cc"), "-o", str(binary), *flags]
    built = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
    assert built.returncode == 0, built.stderr[-2000:]
    return binary


def _run_check(binary: Path, sdf: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(binary), str(sdf)], capture_output=True, text=True, timeout=60,
                          check=False)  # fmt: skip


def _models(stdout: str) -> dict[str, list[str]]:
    return {f[1]: f[2:] for f in (ln.split() for ln in stdout.splitlines()) if f[0] == "model"}


@pytest.mark.parametrize(("profile", "density", "seed"), [("default", "medium", 7),
                                                          ("paper", "high", 3),
                                                          ("arena", "low", 0)])  # fmt: skip
def test_sdformat_loads_the_forest_with_no_error(
    sdf_check: Path, tmp_path: Path, profile: str, density: str, seed: int
) -> None:
    world = world_for_seed(profile, density, seed)
    path = tmp_path / "forest.sdf"
    assert main(["world", "--profile", profile, "--density", density, "--seed", str(seed),
                 "--format", "sdf", "--out", str(path)]) == 0  # fmt: skip
    done = _run_check(sdf_check, path)
    assert done.returncode == 0, done.stdout + done.stderr
    assert done.stdout.splitlines()[0] == "errors 0"
    assert f"world {world_name(world)} {world.n_poles + 2}" in done.stdout
    models = _models(done.stdout)
    assert models["ground"] == ["1", "0", "0", "0", "0", "plane"]
    length = world.pole_z_max_m - world.pole_z_min_m
    z_mid = (world.pole_z_min_m + world.pole_z_max_m) / 2.0
    for k, (x, y) in enumerate(world.poles_xy):
        static, px, py, pz, yaw, shape, radius, height = models[f"pole_{k:03d}"]
        assert (static, shape) == ("1", "cylinder")
        assert (float(px), float(py), float(pz), float(yaw)) == (x, y, z_mid, 0.0)
        assert (float(radius), float(height)) == (world.pole_radius_m, length)
    static, sx, sy, sz, syaw, shape = models["start"]
    assert shape == "visual-only"
    s = world.start
    assert (float(sx), float(sy), float(sz)) == (s.x, s.y, s.z)
    assert math.isclose(float(syaw), s.yaw, abs_tol=1e-12)


def test_sdformat_check_reports_a_broken_file(sdf_check: Path, tmp_path: Path) -> None:
    text = world_to_sdf(world_for_seed("arena", "low", 0))
    path = tmp_path / "broken.sdf"
    path.write_text(text.replace("<radius>0.25</radius>", "<radius>thick</radius>", 1))
    done = _run_check(sdf_check, path)
    assert done.returncode == 1
    assert "Error reading element <radius>" in done.stdout


def test_sdf_holds_every_pole_the_start_and_the_ground() -> None:
    world = world_for_seed("default", "low", 5)
    root = ET.fromstring(world_to_sdf(world).split("\n", 2)[2])  # past the declaration, comment
    assert root.tag == "sdf"
    assert root.get("version") == "1.7"
    (world_el,) = root.findall("world")
    models = {m.get("name"): m for m in world_el.findall("model")}
    assert len(models) == world.n_poles + 2
    poles = np.array([[float(v) for v in models[f"pole_{k:03d}"].findtext("pose", "").split()[:2]]
                      for k in range(world.n_poles)])  # fmt: skip
    np.testing.assert_array_equal(poles, world.poles_xy)  # exact: floats written in full
    cylinder = models["pole_000"].find("link/collision/geometry/cylinder")
    assert cylinder is not None
    assert float(cylinder.findtext("radius", "")) == world.pole_radius_m
    assert float(cylinder.findtext("length", "")) == 5.0
    assert models["start"].find("link/collision") is None  # a marker, nothing to hit
    start_pose = [float(v) for v in models["start"].findtext("pose", "").split()]
    assert start_pose == [world.start.x, world.start.y, world.start.z, 0.0, 0.0, world.start.yaw]
    assert models["ground"].find("link/collision/geometry/plane") is not None


def test_world_command_keeps_json_the_default_and_converts_a_world_file(tmp_path: Path) -> None:
    json_path, sdf_path = tmp_path / "w.json", tmp_path / "w.sdf"
    assert main(["world", "--seed", "4", "--out", str(json_path)]) == 0
    world = World.load(json_path)  # JSON, the default
    assert world == world_for_seed("default", "medium", 4)
    assert (
        main(["world", "--world", str(json_path), "--format", "sdf", "--out", str(sdf_path)]) == 0
    )
    assert sdf_path.read_text() == world_to_sdf(world)
