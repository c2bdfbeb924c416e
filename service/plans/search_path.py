"""Where motion profiles and part limits are found: a station's own folders, then the shipped ones.

Folders are searched in this order, and the first file of a name wins:

1. ``TURNCAL_PROFILES`` / ``TURNCAL_PARTS``: folders separated by ``os.pathsep``;
2. the station file's ``[folders] profiles = [...]`` / ``parts = [...]``
   (relative to the station file);
3. the folders shipped in the package (``turncal.profiles``, ``turncal.profiles.parts``).

A profile is ``<name>.yaml``, a part's limits ``<PART>.yaml``.
"""

from __future__ import annotations

import os
import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

from turncal.service.plans.parts import (
    PART_PATTERN,
    PartError,
    PartLimits,
    check_part_name,
    load_part_file,
)
from turncal.service.plans.profiles import Profile, ProfileError, load_profile_file
from turncal.service.plans.station_file import StationConfig

PROFILES_VARIABLE = "TURNCAL_PROFILES"
PARTS_VARIABLE = "TURNCAL_PARTS"
PROFILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


def shipped_folder(package: str) -> Path:
    """The folder of a data package of turncal (installed as files, never zipped)."""
    return Path(str(files(package)))


@dataclass(frozen=True)
class Folder:
    """One folder on a search path and where it was named (variable, station file, shipped)."""

    path: Path
    origin: str


@dataclass(frozen=True)
class Found:
    """One name on a search path: the file that counts, and the files of that name it shadows."""

    name: str
    path: Path
    origin: str
    shadows: tuple[Path, ...]


def _folders(variable: str, environ: Mapping[str, str], named: tuple[str, ...]) -> list[Folder]:
    found = [Folder(Path(text), variable) for text in environ.get(variable, "").split(os.pathsep)]
    found += [Folder(Path(text), "station file") for text in named]
    return [folder for folder in found if str(folder.path) not in ("", ".")]


def _listing(folders: tuple[Folder, ...], pattern: str) -> list[Found]:
    """Every ``*.yaml`` name along ``folders`` whose stem matches ``pattern``, sorted."""
    seen: dict[str, list[tuple[Path, str]]] = {}
    for folder in folders:
        for path in sorted(folder.path.glob("*.yaml")):
            if re.fullmatch(pattern, path.stem):
                seen.setdefault(path.stem, []).append((path, folder.origin))
    return [
        Found(name, paths[0][0], paths[0][1], tuple(path for path, _ in paths[1:]))
        for name, paths in sorted(seen.items())
    ]


def _first(folders: tuple[Folder, ...], name: str) -> Path | None:
    paths: Iterator[Path] = (folder.path / f"{name}.yaml" for folder in folders)
    return next((path for path in paths if path.is_file()), None)


def _where(folders: tuple[Folder, ...]) -> str:
    return ", ".join(f"{folder.path} ({folder.origin})" for folder in folders)


@dataclass(frozen=True)
class SearchPath:
    """The folders profiles and part limits are looked up in, in order."""

    profile_folders: tuple[Folder, ...]
    part_folders: tuple[Folder, ...]

    @classmethod
    def of(
        cls, station: StationConfig | None = None, environ: Mapping[str, str] | None = None
    ) -> SearchPath:
        """The search path of a station (None: the environment's folders and the shipped ones)."""
        environ = os.environ if environ is None else environ
        named = station.folders if station is not None else None
        profiles = _folders(PROFILES_VARIABLE, environ, tuple(named.profiles) if named else ())
        parts = _folders(PARTS_VARIABLE, environ, tuple(named.parts) if named else ())
        profiles.append(Folder(shipped_folder("turncal.profiles"), "shipped"))
        parts.append(Folder(shipped_folder("turncal.profiles.parts"), "shipped"))
        return cls(tuple(profiles), tuple(parts))

    # -- profiles --------------------------------------------------------------

    def profiles(self) -> list[Found]:
        """Every profile name on the path, with its file and origin."""
        return _listing(self.profile_folders, PROFILE_NAME.pattern)

    def profile(self, name: str) -> Profile:
        """The profile of this name (never a path: the API must not read arbitrary files)."""
        if not PROFILE_NAME.match(name):
            raise ProfileError(f"{name!r} is not a profile name")
        path = _first(self.profile_folders, name)
        if path is None:
            known = ", ".join(found.name for found in self.profiles()) or "none"
            raise ProfileError(
                f"unknown profile {name!r}; available: {known} "
                f"(searched {_where(self.profile_folders)})"
            )
        return load_profile_file(path)

    # -- parts -----------------------------------------------------------------

    def parts(self) -> list[Found]:
        """Every part number with a limits file on the path, with its file and origin."""
        return _listing(self.part_folders, PART_PATTERN)

    def part(self, part: str) -> PartLimits:
        """The limits of a part number; PartError if unknown or invalid."""
        check_part_name(part)
        path = _first(self.part_folders, part)
        if path is None:
            known = ", ".join(found.name for found in self.parts()) or "none"
            raise PartError(
                f"unknown part {part!r}: no {part}.yaml in {_where(self.part_folders)}; "
                f"known parts: {known}"
            )
        return load_part_file(path, part)


def load_profile(name_or_path: str | Path, search: SearchPath | None = None) -> Profile:
    """A profile from a ``.yaml`` path, or by name along ``search`` (default: the environment)."""
    text = str(name_or_path)
    if isinstance(name_or_path, Path) or text.endswith((".yaml", ".yml")) or "/" in text:
        return load_profile_file(Path(text))
    return (search or SearchPath.of()).profile(text)
