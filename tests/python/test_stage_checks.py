"""One set of stage checks behind three callers. A stage that `skelcache validate` rejects is
refused by bake and resolve (exit 1, one line naming the prim and the time sample, nothing
written) and reported by UsdValidation once skelcache's validators are registered, run through
pxr's own API; a corrupt model payload is reported by validate and UsdValidation as bake refuses
it. The clean rig passes all of them."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from conftest import ROOT, console_script, run

ANIM, BODY, MODEL = "/Character/Skeleton/Anim", "/Character/Body", "/Character/DetailModel"
SAMPLE = 5.0  # the time sample the per-sample edits break
PLUGIN = "skelcache.usd.validators"


def _edited(edit):
    """A case maker: a copy of the rig, edited in place by `edit(stage)`."""
    def make(rig, folder):
        from pxr import Usd

        path = folder / "rig.usda"
        shutil.copy(rig, path)
        stage = Usd.Stage.Open(str(path))
        edit(stage)
        stage.GetRootLayer().Save()
        return path
    return make


def _shorten(prim_path, attr_name):
    def edit(stage):
        attr = stage.GetPrimAtPath(prim_path).GetAttribute(attr_name)
        assert SAMPLE in attr.GetTimeSamples()
        attr.Set(list(attr.Get(SAMPLE))[:-1], SAMPLE)
    return edit


def _joint_typo(stage):
    attr = stage.GetPrimAtPath(ANIM).GetAttribute("joints")
    joints = list(attr.Get())
    joints[-1] += "_typo"
    attr.Set(joints)


def _vertex_count(stage):
    attr = stage.GetPrimAtPath(MODEL).GetAttribute("skelcache:vertexCount")
    attr.Set(attr.Get() - 1)


def _payload(corrupt):
    def edit(stage):
        from pxr import Vt

        attr = stage.GetPrimAtPath(MODEL).GetAttribute("skelcache:payload")
        payload = corrupt(bytearray(np.asarray(attr.Get(), dtype=np.uint8).tobytes()))
        attr.Set(Vt.UCharArray.FromNumpy(np.frombuffer(bytes(payload), dtype=np.uint8)))
    return edit


def _flip(payload):
    payload[len(payload) // 2] ^= 0xFF
    return payload


def _model_deactivated_in_an_edit_layer(rig, folder):
    """As a DCC removes a prim it does not own: an override layer over the untouched rig."""
    shutil.copy(rig, folder / "rig.usda")
    path = folder / "edit.usda"
    path.write_text('#usda 1.0\n(\n    subLayers = [@./rig.usda@]\n)\n\nover "Character"\n{\n    over "DetailModel" (\n        active = false\n    )\n    {\n    }\n}\n')
    return path


# name: (make the stage, the prim named, the check, a fragment of the message)
REFUSED = {
    "rotations-short-at-one-sample": (_edited(_shorten(ANIM, "rotations")), ANIM, "animation-array-size", f"rotations at time {SAMPLE}"),
    "animation-joint-typo": (_edited(_joint_typo), ANIM, "animation-joints", "_typo"),
    "shape-weights-short-at-one-sample": (_edited(_shorten(ANIM, "blendShapeWeights")), ANIM, "blend-shape-weights-size", f"blendShapeWeights at time {SAMPLE}"),
    "model-prim-deleted": (_edited(lambda stage: stage.RemovePrim(MODEL)), BODY, "detail-model-missing", MODEL),
    "model-prim-deactivated": (_model_deactivated_in_an_edit_layer, BODY, "detail-model-missing", MODEL),
    "model-vertex-count-changed": (_edited(_vertex_count), MODEL, "detail-model-vertex-count", "trained on"),
    "payload-flipped-byte": (_edited(_payload(_flip)), MODEL, "detail-model-payload", "checksum mismatch"),
    "payload-truncated": (_edited(_payload(lambda p: p[:-100])), MODEL, "detail-model-payload", "truncated"),
    "payload-bad-magic": (_edited(_payload(lambda p: b"XXDETAIL" + p[8:])), MODEL, "detail-model-payload", "SKDETAIL"),
}


@pytest.fixture(scope="module")
def stages(small_rig, tmp_path_factory):
    """Each broken stage in a folder of its own, and the clean rig."""
    made = {}
    for name, (make, *_) in REFUSED.items():
        made[name] = make(small_rig, tmp_path_factory.mktemp(name))
    clean = tmp_path_factory.mktemp("clean") / "rig.usda"
    shutil.copy(small_rig, clean)
    made["clean"] = clean
    return made


@pytest.fixture(scope="module")
def usd_validation(stages):
    """Every stage through pxr's UsdValidation alone, in a fresh interpreter that does not import
    skelcache: its validators come from the plugin path (PXR_PLUGINPATH_NAME), as in a pipeline."""
    script = (
        "import json, sys\n"
        "from pxr import Usd, UsdValidation\n"
        "registry = UsdValidation.ValidationRegistry()\n"
        "context = UsdValidation.ValidationContext(registry.GetOrLoadAllValidators())\n"
        "out = {'loaded': sorted(str(m.name) for m in registry.GetValidatorMetadataForKeyword('SkelcacheValidators') if registry.HasValidator(m.name)),\n"
        "       'stages': {}}\n"
        "for name, path in json.loads(sys.argv[1]).items():\n"
        "    stage = Usd.Stage.Open(path)  # alive while the sites are read\n"
        "    errors = context.Validate(stage)\n"
        "    out['stages'][name] = [{'validator': str(e.GetValidator().GetMetadata().name), 'name': str(e.GetName()),\n"
        "                            'error': e.GetType() == UsdValidation.ValidationErrorType.Error,\n"
        "                            'prims': [str(s.GetPrim().GetPath()) for s in e.GetSites()], 'message': e.GetMessage()} for e in errors]\n"
        "print(json.dumps(out))\n"
    )
    env = dict(os.environ, PXR_PLUGINPATH_NAME=os.pathsep.join(str(ROOT / "python/skelcache/usd/plugins" / p) for p in ("schema", "validators")))
    paths = json.dumps({name: str(path) for name, path in stages.items()})
    result = subprocess.run([sys.executable, "-c", script, paths], capture_output=True, text=True, env=env, timeout=300)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout)


@pytest.mark.parametrize("command", ["bake", "resolve"])
@pytest.mark.parametrize("name", sorted(REFUSED))
def test_bake_and_resolve_refuse_the_stage_naming_the_prim(stages, name, command, tmp_path):
    _, prim, _, fragment = REFUSED[name]
    stage = stages[name]
    before = {p: p.read_bytes() for p in stage.parent.iterdir()}
    out = tmp_path / ("baked.pc2" if command == "bake" else "weights.usda")
    result = run(console_script(), command, str(stage), "-o", str(out))
    assert result.returncode == 1, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr  # no pxr warning, no traceback
    assert stage.name in lines[0] and prim in lines[0] and fragment in lines[0], lines[0]
    assert list(tmp_path.iterdir()) == []  # no output, no temporary left
    assert {p: p.read_bytes() for p in stage.parent.iterdir()} == before


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_validate_reports_the_error_on_its_prim(stages, name):
    _, prim, check, fragment = REFUSED[name]
    result = run(console_script(), "validate", str(stages[name]), "--json")
    assert result.returncode == 1, result.stdout + result.stderr
    errors = [p for p in json.loads(result.stdout)["problems"] if p["severity"] == "error"]
    assert any(p["prim"] == prim and p["check"] == check and fragment in p["message"] for p in errors), errors


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_usd_validation_with_skelcache_validators_reports_the_error(usd_validation, name):
    _, prim, check, fragment = REFUSED[name]
    ours = [e for e in usd_validation["stages"][name] if e["validator"].startswith(PLUGIN + ":")]
    assert any(e["error"] and e["name"] == check and prim in e["prims"] and fragment in e["message"] for e in ours), usd_validation["stages"][name]


def test_the_clean_rig_passes_every_caller(stages, usd_validation, tmp_path):
    assert usd_validation["loaded"] == [f"{PLUGIN}:{name}" for name in ("DetailModelChecker", "FiniteValuesChecker", "MeshChecker", "SkelRootChecker", "SkeletonChecker")]
    assert usd_validation["stages"]["clean"] == []
    result = run(console_script(), "validate", str(stages["clean"]))
    assert result.returncode == 0 and result.stdout.strip().endswith("(0 errors, 0 warnings)"), result.stdout
    for command, out in (("bake", tmp_path / "baked.pc2"), ("resolve", tmp_path / "weights.usda")):
        result = run(console_script(), command, str(stages["clean"]), "-o", str(out))
        assert result.returncode == 0 and out.is_file(), result.stderr


def test_importing_skelcache_registers_the_validators_in_process(stages):
    """The other registration: `import skelcache.usd` registers schemas/ with Plug before the
    UsdValidation registry is first used, so that process's registry holds the validators. A
    fresh interpreter checks it: in pytest's own, earlier tests may have used the registry first."""
    script = f"""
import json, sys
from pxr import Usd, UsdValidation
import skelcache.usd
validator = UsdValidation.ValidationRegistry().GetOrLoadValidatorByName("{PLUGIN}:DetailModelChecker")
if validator is None:
    sys.exit("no validator")
stage = Usd.Stage.Open(sys.argv[1])
errors = UsdValidation.ValidationContext([validator]).Validate(stage)
print(json.dumps([[e.GetName(), [str(s.GetPrim().GetPath()) for s in e.GetSites()]] for e in errors]))
"""
    result = subprocess.run([sys.executable, "-c", script, str(stages["payload-bad-magic"])], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout.strip().splitlines()[-1]) == [["detail-model-payload", [MODEL]]]


def test_a_bake_without_detail_skips_only_the_checks_of_the_detail(stages, tmp_path):
    """--no-detail reads neither the model nor the shapes' weights: their errors do not stop it,
    the joint motion's still do."""
    for name in ("payload-flipped-byte", "shape-weights-short-at-one-sample", "model-prim-deleted"):
        out = tmp_path / f"{name}.pc2"
        result = run(console_script(), "bake", str(stages[name]), "--no-detail", "-o", str(out))
        assert result.returncode == 0 and out.is_file(), result.stderr
    out = tmp_path / "rotations.pc2"
    result = run(console_script(), "bake", str(stages["rotations-short-at-one-sample"]), "--no-detail", "-o", str(out))
    assert result.returncode == 1 and ANIM in result.stderr and not out.exists(), result.stderr
