"""A batch manifest (batch-manifest.schema.json beside this file): shots with their input, the steps to
run and their outputs, defaults shared by every shot. Loaded, checked against the schema and
resolved into `Shot`s before anything runs, so a bad manifest is refused naming the shot and the
field."""

from __future__ import annotations

import fnmatch
import glob
import json
import math
import os
import stat
import string
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterator

from .._extras import require
from .._native import SkelcacheError

# Read options of the input, passed to convert as they are.
READ_FIELDS = ("topology", "skeleton", "fps", "clip", "prim")
PATH_FIELDS = ("topology", "skeleton")


class ManifestError(SkelcacheError):
    pass


@dataclass(frozen=True)
class Shot:
    """One shot, every template filled and every path absolute."""

    index: int
    name: str
    input: Path
    rig: Path
    output_dir: Path
    read: dict[str, Any]  # topology, skeleton (paths), fps, clip, prim
    convert: dict[str, Any]  # convert's keyword options
    bake_outputs: tuple[Path, ...] = ()
    bake_stage: Path | None = None  # an edit layer to bake instead of the rig
    bake_options: dict[str, Any] = field(default_factory=dict)
    validate: bool = True

    def input_fields(self) -> list[tuple[str, Path]]:
        """The shot's inputs with the manifest field that names each."""
        fields = [("input", self.input), *((k, Path(self.read[k])) for k in PATH_FIELDS if k in self.read)]
        return fields + ([("bake.edit", self.bake_stage)] if self.bake_stage else [])

    def inputs(self) -> list[Path]:
        """The files whose bytes the shot's outputs are made from."""
        return [file for _, file in self.input_fields()]

    def outputs(self) -> list[Path]:
        return [self.rig, *self.bake_outputs]

    def written(self) -> list[tuple[str, Path]]:
        """Every file the shot writes (outputs and report) with the field it comes from."""
        return [("rig", self.rig), *(("bake.outputs", o) for o in self.bake_outputs), ("report", self.report)]

    @property
    def report(self) -> Path:
        """The shot's review report (skelcache report), beside its rig."""
        return self.rig.with_name(f"{self.rig.stem}.report.html")

    def options(self) -> dict[str, Any]:
        """Everything but the files' bytes that decides the outputs (for the fingerprint)."""
        return {
            "input": str(self.input), "rig": str(self.rig), "read": {k: str(v) for k, v in self.read.items()},
            "convert": self.convert, "bake_outputs": [str(p) for p in self.bake_outputs],
            "bake_stage": str(self.bake_stage) if self.bake_stage else None, "bake_options": self.bake_options,
            "validate": self.validate,
        }


@dataclass(frozen=True)
class Manifest:
    path: Path
    shots: tuple[Shot, ...]


def schema_path() -> Path:
    """The manifest's JSON Schema, shipped beside this module."""
    return Path(__file__).resolve().with_name("batch-manifest.schema.json")


def _read(path: Path) -> dict[str, Any]:
    try:
        text = path.read_bytes()
    except OSError as e:
        raise ManifestError(f"{path}: cannot read the manifest: {e.strerror}") from None
    kind = "JSON" if path.suffix.lower() == ".json" else "TOML"
    try:
        # utf-8-sig: an editor's byte-order mark is not part of the text (json.loads skips it too).
        data = json.loads(text) if kind == "JSON" else tomllib.loads(text.decode("utf-8-sig"))
    except (ValueError, UnicodeDecodeError) as e:  # tomllib.TOMLDecodeError and json errors are ValueErrors
        raise ManifestError(f"{path}: not a valid {kind} manifest: {e}") from None
    except RecursionError:
        raise ManifestError(f"{path}: not a valid {kind} manifest: its arrays or tables nest too deeply") from None
    if not isinstance(data, dict):
        raise ManifestError(f"{path}: the manifest is a {type(data).__name__}, not a table of shots")
    return data


def _where(data: dict[str, Any], location: list) -> str:
    """`shot 'hero': convert.bones` for a schema error at shot[3].convert.bones."""
    if len(location) >= 2 and location[0] == "shot" and isinstance(location[1], int):
        shots = data.get("shot", [])
        shot = shots[location[1]] if location[1] < len(shots) else {}
        name = shot.get("name") if isinstance(shot, dict) else None
        rest = ".".join(str(p) for p in location[2:])
        return f"shot {name!r}" + (f": {rest}" if rest else "") if name else f"shot {location[1] + 1}" + (f": {rest}" if rest else "")
    return ".".join(str(p) for p in location) or "the manifest"


def _check_schema(path: Path, data: dict[str, Any]) -> None:
    jsonschema = require("jsonschema", f"checking the batch manifest {path}")
    schema = json.loads(schema_path().read_text())
    try:
        errors = list(jsonschema.Draft202012Validator(schema).iter_errors(data))
    except RecursionError:
        raise ManifestError(f"{path}: a value nests too deeply") from None
    if errors:
        # The deepest error names the field (a shot's "unevaluated properties" error only follows from it).
        first = max(errors, key=lambda e: len(e.absolute_path))
        more = f" ({len(errors) - 1} more)" if len(errors) > 1 else ""
        raise ManifestError(f"{path}: {_where(data, list(first.absolute_path))}: {first.message}{more}")


def _merged(defaults: dict[str, Any], shot: dict[str, Any]) -> dict[str, Any]:
    out = dict(defaults)
    for key, value in shot.items():
        out[key] = {**out[key], **value} if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def _fill(text: str, values: dict[str, str], where: str) -> str:
    """`text` with each {name} replaced: names only, never str.format's attributes, indices,
    conversions or format specs ({shot.__class__}, {shot:>99999999999})."""
    out = []
    try:
        parts = list(string.Formatter().parse(text))
    except ValueError as e:
        raise ManifestError(f"{where}: {text!r}: {e} (write a brace as {{{{ or }}}})") from None
    for literal, name, spec, conversion in parts:
        out.append(literal)
        if name is None:
            continue
        if name not in values or spec or conversion:
            raise ManifestError(f"{where}: {text!r}: unknown template {{{name}{'!' + conversion if conversion else ''}{':' + spec if spec else ''}}} "
                                "(use {shot}, {output_dir}, {manifest_dir})")
        out.append(values[name])
    return "".join(out)


class _PathResolver:
    """Absolute paths with their links resolved, as Path.resolve gives them, each folder's real
    path found once for every file in it (a manifest of ten thousand shots names four paths each)."""

    def __init__(self) -> None:
        self.folders: dict[str, str] = {}

    def __call__(self, path: str) -> Path:
        # Not abspath: it folds "link/.." before the link is followed.
        return Path(self._real(path if os.path.isabs(path) else os.path.join(os.getcwd(), path)))

    def _real(self, path: str) -> str:
        folder, name = os.path.split(path)
        if not name:  # the root
            return path
        if name in (".", ".."):
            return os.path.realpath(path)
        if folder not in self.folders:
            self.folders[folder] = self._real(folder)
        full = os.path.join(self.folders[folder], name)
        return os.path.realpath(full) if os.path.islink(full) else full


def _frames(value: Any, where: str) -> tuple[float, float]:
    first, last = value
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (first, last)) or first > last:
        raise ManifestError(f"{where}: bake.frames: {list(value)!r} is not a range FIRST <= LAST of finite time codes")
    return (first, last)


def load(path: str | Path, task: int | None = None) -> Manifest:
    """Loads and checks a manifest; every error names the shot and the field. With `task`, for a
    farm's task of one shot, only that shot and the defaults are checked against the schema (at
    ten thousand shots the whole check costs seconds per task); every shot is still resolved, and
    the outputs checked against every input."""
    path = Path(path).resolve()
    data = _read(path)
    shots_data = data.get("shot")
    one = isinstance(shots_data, list) and task is not None and 0 <= task < len(shots_data)
    _check_schema(path, {**data, "shot": [shots_data[task]]} if one else data)
    try:
        return _resolve(path, data)
    except (KeyError, TypeError, AttributeError, ValueError) as e:
        if not one:
            raise
        _check_schema(path, data)  # another shot is malformed: say where
        raise ManifestError(f"{path}: {e}") from None


def _resolve(path: Path, data: dict[str, Any]) -> Manifest:
    base = path.parent
    seen: set[str] = set()
    shots = []
    real = _PathResolver()
    for index, raw in enumerate(data["shot"]):
        name = raw["name"]
        where = f"{path}: shot {name!r}"
        if name in seen:
            raise ManifestError(f"{where}: the name is used by an earlier shot")
        seen.add(name)
        s = _merged(data.get("defaults", {}), raw)
        values = {"shot": name, "manifest_dir": str(base)}

        def resolve(text: str, field_name: str) -> Path:
            return real(os.path.join(base, _fill(text, values, f"{where}: {field_name}")))

        values["output_dir"] = str(resolve(s.get("output_dir", "{manifest_dir}/out/{shot}"), "output_dir"))
        rig = resolve(s.get("rig", "{output_dir}/{shot}_rig.usdc"), "rig")
        if rig.suffix.lower() not in (".usd", ".usda", ".usdc"):
            raise ManifestError(f"{where}: rig: {rig.name}: a rig stage is .usd, .usda or .usdc")
        read = {k: s[k] for k in READ_FIELDS if k in s}
        for k in PATH_FIELDS:
            if k in read:
                read[k] = resolve(read[k], k)
        source = resolve(s["input"], "input")
        for file, field_name in [(source, "input"), *((read[k], k) for k in PATH_FIELDS if k in read)]:
            if not file.exists() and not any(c in str(file) for c in "*?"):
                raise ManifestError(f"{where}: {field_name}: {file} does not exist")
        bake = s.get("bake", {})
        outputs = tuple(resolve(o, "bake.outputs") for o in bake.get("outputs", []))
        stage = resolve(bake["edit"], "bake.edit") if "edit" in bake else None
        options = {k: v for k, v in bake.items() if k in ("no_detail", "confidence_primvar")}
        if "frames" in bake:
            options["frames"] = _frames(bake["frames"], where)
        shots.append(Shot(index, name, source, rig, Path(values["output_dir"]), read, dict(s.get("convert", {})),
                          outputs, stage, options, bool(s.get("validate", True))))
    every = [(o, shot.name) for shot in shots for _, o in shot.written()]
    owners: dict[Path, str] = {}
    for output, name in every:
        if output in owners and owners[output] != name:
            raise ManifestError(f"{path}: shot {name!r}: {output} is also an output of shot {owners[output]!r}")
        owners[output] = name
    _refuse_outputs_over_inputs(path, shots)
    return Manifest(path, tuple(shots))


def _is_pattern(file: Path | str) -> bool:
    return any(c in str(file) for c in "*?")


def _glob_matches(file: str, pattern: str) -> bool:
    """Whether a glob matches `file` (a wildcard stays within one component, as in glob)."""
    parts, wanted = file.split(os.sep), pattern.split(os.sep)
    return len(parts) == len(wanted) and all(fnmatch.fnmatchcase(f, p) for f, p in zip(parts, wanted))


def _stat(file: str) -> os.stat_result | None:
    """The file's stat (its device and inode name one file under two names: a hard link, a link,
    a bind mount), if it exists."""
    try:
        return os.stat(file)
    except (OSError, ValueError):
        return None


def _refuse_outputs_over_inputs(path: Path, shots: list[Shot]) -> None:
    """No shot writes over an input of any shot, its own included: the same file (by resolved
    path, or by inode when both exist: a hard link), a folder holding an input (an OBJ-sequence
    output replaces its folder), a file inside an input folder (an OBJ sequence), or a file an
    input's glob matches. The inputs are indexed once (by path strings: pathlib's objects cost
    seconds at ten thousand shots), so a large manifest is checked in one pass over its outputs."""
    Owner = tuple[str, str, str]  # shot, field, input
    by_path: dict[str, Owner] = {}
    by_inode: dict[tuple[int, int], Owner] = {}
    by_ancestor: dict[str, Owner] = {}  # every folder above an input
    folders: dict[str, Owner] = {}  # the inputs that are folders (OBJ sequences)
    patterns: dict[str, list[Owner]] = {}  # glob inputs by the folder above their first wildcard
    real_folders: dict[str, str] = {}

    def realpath(file: str) -> str:
        """The file in its folder's real path, resolved once for all the files in it (a link that
        is the file itself leads to an inode that by_inode holds)."""
        folder, name = os.path.split(file)
        if folder not in real_folders:
            real_folders[folder] = os.path.realpath(folder)
        return os.path.join(real_folders[folder], name)

    def above(file: str, owner: Owner) -> None:
        for parent in _parents(file):
            if parent in by_ancestor:
                break  # and so is every folder above it
            by_ancestor[parent] = owner

    for shot in shots:
        for field_name, file in shot.input_fields():
            file = os.path.abspath(file)
            pattern = _is_pattern(file)
            # A glob's matches are named as themselves.
            for match in sorted(glob.glob(file)) if pattern else [file]:
                found = (shot.name, field_name, match)
                st = _stat(match)
                for key in {match, realpath(match)}:
                    by_path.setdefault(key, found)
                    above(key, found)
                    if st is not None and stat.S_ISDIR(st.st_mode):
                        folders.setdefault(key, found)
                if st is not None:
                    by_inode.setdefault((st.st_dev, st.st_ino), found)
            if pattern:
                folder = os.path.dirname(file)
                while _is_pattern(folder):
                    folder = os.path.dirname(folder)
                patterns.setdefault(folder, []).append((shot.name, field_name, file))
                # The folder the matches are in: an output replacing it replaces them.
                by_ancestor.setdefault(folder, (shot.name, field_name, file))
                above(folder, (shot.name, field_name, file))

    def conflict(output: str) -> tuple[Owner, str] | None:
        names = [output, realpath(output)]
        for key in names:
            if key in by_path:
                return by_path[key], "it is {whose} ({input})"
        st = _stat(output)
        if st is not None and (st.st_dev, st.st_ino) in by_inode:
            return by_inode[st.st_dev, st.st_ino], "it is the same file as {whose} ({input})"
        for key in names:
            if key in by_ancestor:
                return by_ancestor[key], "it is a folder holding {whose} ({input})"
        for key in names if folders else []:
            for parent in _parents(key):
                if parent in folders:
                    return folders[parent], "it is inside {whose}, a folder ({input})"
        # A glob input matching the output, or the frames an OBJ-sequence output writes in it
        # (`frame_<number>.obj`), would read them as input.
        for key in names if patterns else []:
            for probe, what in ((key, "it"), (os.path.join(key, "frame_0000.obj"), "the OBJ frames it would hold")):
                for parent in _parents(probe):
                    for owner in patterns.get(parent, []):
                        if _glob_matches(probe, owner[2]):
                            return owner, "{whose}, the pattern {input}, matches " + what
        return None

    for shot in shots:
        for out_field, output in shot.written():
            found = conflict(os.path.abspath(output))
            if found:
                (other, in_field, input_file), text = found
                whose = f"the shot's own {in_field}" if other == shot.name else f"the {in_field} of shot {other!r}"
                raise ManifestError(f"{path}: shot {shot.name!r}: {out_field}: refusing to write {output}: "
                                    + text.format(whose=whose, input=input_file))


def _parents(path: str) -> Iterator[str]:
    """The folders above an absolute path, nearest first."""
    while (parent := os.path.dirname(path)) != path:
        yield parent
        path = parent
