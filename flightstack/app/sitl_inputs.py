"""Files a SITL run is given (``--world FILE``, ``--faults FILE``), staged into its run folder.

Each is checked here only as far as the flight stack can without the emulator (readable,
JSON / TOML, a world of the run's profile); the emulator validates the rest when it starts
and a bad file ends the run before take-off with its one-line message. The copies make the
run folder self-contained: ``summary.json`` names them, and the run can be flown again from
the folder alone.
"""

from __future__ import annotations

import shutil
import tomllib
from pathlib import Path

from flightstack.app.coverage import TrueWorld
from flightstack.core.errors import ConfigError

FAULTS_NAME = "faults.toml"
"""Name of the fault file's copy in the run folder."""
WORLD_NAME = "world.json"
"""Name of the world file (given or generated) in the run folder."""


def stage_world(source: Path, profile: str, run_dir: Path) -> TrueWorld:
    """Copy a given world file into ``run_dir`` and read it.

    Args:
        source: A ``sim_hil world`` JSON file.
        profile: The run's profile; the world must have been drawn for it (the mission's
            sensors, speeds and map follow the profile, the emulator's follow the world).
        run_dir: The run folder.

    Returns:
        The world, as the coverage measure reads it.

    Raises:
        ConfigError: Unreadable, not a world file, or of another profile.
    """
    world = TrueWorld.load(source)
    if world.profile and world.profile != profile:
        raise ConfigError(
            f"world file {source} is of profile {world.profile!r}, the run of {profile!r} "
            f"(pass --profile {world.profile})"
        )
    target = run_dir / WORLD_NAME
    if source.resolve() != target.resolve():
        shutil.copyfile(source, target)
    return world


def stage_faults(source: Path | None, run_dir: Path) -> Path | None:
    """Copy a fault file into ``run_dir`` (as ``faults.toml``); its path there, or None.

    Raises:
        ConfigError: Unreadable or not TOML (its keys are the emulator's to check).
    """
    if source is None:
        return None
    try:
        text = source.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"cannot read faults file {source}: {e}") from e
    try:
        tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"faults file {source} is not valid TOML: {e}") from e
    target = run_dir / FAULTS_NAME
    if source.resolve() != target.resolve():
        target.write_text(text, encoding="utf-8")
    return target
