"""glTF characters keep what a renderer needs: each mesh with its name, its UVs and its textured
material in the rig stage (checked with pxr against the file read by pygltflib, and in Blender) and
in the USD bake of it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import DATA, run

pxr = pytest.importorskip("pxr")


def _gltf_uvs(path):
    """TEXCOORD_0 of every primitive of the file's first mesh, read with pygltflib, v flipped to USD's st."""
    import pygltflib

    gltf = pygltflib.GLTF2().load(str(path))
    gltf.convert_buffers(pygltflib.BufferFormat.BINARYBLOB)
    blob = gltf.binary_blob()
    out = []
    for primitive in gltf.meshes[0].primitives:
        accessor = gltf.accessors[primitive.attributes.TEXCOORD_0]
        view = gltf.bufferViews[accessor.bufferView]
        buffer = blob
        start = (view.byteOffset or 0) + (accessor.byteOffset or 0)
        stride = view.byteStride or 8
        raw = np.frombuffer(buffer[start:start + stride * accessor.count], dtype=np.uint8).reshape(accessor.count, stride)[:, :8]
        uv = raw.copy().view(np.float32).reshape(-1, 2)
        out.append(np.stack([uv[:, 0], 1.0 - uv[:, 1]], axis=1))
    return out


@pytest.mark.parametrize("name, clip", [("Fox.glb", "Walk"), ("CesiumMan.gltf", None)])
def test_gltf_rig_stage_has_its_uvs_and_textured_material(name, clip, tmp_path, skelcache_cli):
    from pxr import Usd, UsdGeom, UsdShade

    source = DATA / "gltf" / name
    rig = tmp_path / "rig.usdc"
    args = ["convert", str(source), "-o", str(rig), "--bones", "8", "--model", "linear"] + (["--clip", clip] if clip else [])
    done = run(skelcache_cli, *args)
    assert done.returncode == 0, done.stderr
    stage = Usd.Stage.Open(str(rig))
    meshes = [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    expected = _gltf_uvs(source)
    assert len(meshes) == len(expected)
    for mesh, uv in zip(meshes, expected):
        st = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("st")
        assert st.GetInterpolation() == "vertex"
        np.testing.assert_allclose(np.asarray(st.Get()), uv, atol=1e-6)
        material, _ = UsdShade.MaterialBindingAPI(mesh.GetPrim()).ComputeBoundMaterial()
        assert material, mesh.GetPath()
        shader = material.ComputeSurfaceSource()[0]
        assert shader.GetIdAttr().Get() == "UsdPreviewSurface"
        texture = shader.GetInput("diffuseColor").GetConnectedSources()[0][0].source
        file = UsdShade.Shader(texture.GetPrim()).GetInput("file").Get()
        assert file.resolvedPath and (rig.parent / file.path).stat().st_size > 1000, file
    # pxr's validators and skelcache's pass the materials (a primvar reader's varname is a string).
    done = run(skelcache_cli, "validate", str(rig))
    assert done.returncode == 0, done.stdout
    baked = tmp_path / "baked.usda"
    done = run(skelcache_cli, "bake", str(rig), "-o", str(baked))
    assert done.returncode == 0, done.stderr
    baked_stage = Usd.Stage.Open(str(baked))
    for mesh, uv in zip(meshes, expected):
        prim = baked_stage.GetPrimAtPath(mesh.GetPath())
        np.testing.assert_allclose(np.asarray(UsdGeom.PrimvarsAPI(prim).GetPrimvar("st").Get()), uv, atol=1e-6)
        assert UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]


@pytest.mark.parametrize("name, clip", [("Fox.glb", "Walk"), ("CesiumMan.gltf", None)])
def test_blender_opens_the_rig_with_its_uv_map_and_texture(name, clip, tmp_path, skelcache_cli):
    from test_asset import _blender

    rig = tmp_path / "rig.usdc"
    done = run(skelcache_cli, "convert", str(DATA / "gltf" / name), *(["--clip", clip] if clip else []), "--bones", "8", "--model", "linear", "-o", str(rig))
    assert done.returncode == 0, done.stderr
    opened = _blender(rig, tmp_path / "rig.json", 0)
    (mesh,) = [m for m in opened.values() if m["armature"]]
    assert list(mesh["uv_maps"]) == ["st"] and len(mesh["materials"]) == 1
    assert mesh["textures"] and all(w > 0 and h > 0 for w, h in mesh["textures"]), mesh["textures"]


def test_robot_keeps_its_meshes_and_their_names(tmp_path, skelcache_cli):
    from pxr import Usd, UsdGeom

    rig = tmp_path / "robot.usdc"
    done = run(skelcache_cli, "convert", str(DATA / "gltf" / "RobotExpressive.glb"), "--clip", "Wave", "--bones", "12", "--model", "linear", "-o", str(rig), "--json")
    assert done.returncode == 0, done.stderr
    stage = Usd.Stage.Open(str(rig))
    names = [p.GetName() for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    info = json.loads(run(skelcache_cli, "info", str(DATA / "gltf" / "RobotExpressive.glb"), "--json").stdout)
    nodes = [m.split("/")[0] for m in info["meshes"]]
    # The robot's nodes are uniquely named: each Mesh is its node's name, in the file's order.
    assert len(set(nodes)) == len(nodes) == 19
    assert names == nodes
    assert "Head_2" in names and "Torso_2" in names


def _image_bytes(gltf, index: int) -> bytes:
    view = gltf.bufferViews[gltf.images[index].bufferView]
    return gltf.binary_blob()[(view.byteOffset or 0):(view.byteOffset or 0) + view.byteLength]


@pytest.mark.parametrize("glb_rig", [False, True])
def test_baked_glb_keeps_the_uvs_and_textured_material_and_passes_the_khronos_validator(glb_rig, tmp_path, skelcache_cli):
    import shutil
    import subprocess

    import pygltflib

    from conftest import ROOT

    source = DATA / "gltf" / "Fox.glb"
    rig, out = tmp_path / "fox.usdc", tmp_path / "fox.glb"
    done = run(skelcache_cli, "convert", str(source), "--clip", "Walk", "--bones", "8", "--model", "linear", "-o", str(rig))
    assert done.returncode == 0, done.stderr
    done = run(skelcache_cli, "bake", str(rig), "-o", str(out), *(["--glb-rig"] if glb_rig else []))
    assert done.returncode == 0, done.stderr
    original, baked = pygltflib.GLTF2().load(str(source)), pygltflib.GLTF2().load(str(out))
    (primitive,) = baked.meshes[0].primitives
    material = baked.materials[primitive.material]
    texture = baked.textures[material.pbrMetallicRoughness.baseColorTexture.index]
    # The image the original's material reads, byte for byte.
    source_material = original.materials[original.meshes[0].primitives[0].material]
    source_texture = original.textures[source_material.pbrMetallicRoughness.baseColorTexture.index]
    assert _image_bytes(baked, texture.source) == _image_bytes(original, source_texture.source)
    accessor = baked.accessors[primitive.attributes.TEXCOORD_0]
    view = baked.bufferViews[accessor.bufferView]
    uv = np.frombuffer(baked.binary_blob()[(view.byteOffset or 0):(view.byteOffset or 0) + 8 * accessor.count], dtype=np.float32).reshape(-1, 2)
    expected = _gltf_uvs(source)[0]
    np.testing.assert_allclose(uv, np.stack([expected[:, 0], 1.0 - expected[:, 1]], axis=1), atol=1e-6)
    node = shutil.which("node")
    assert node, "node is needed for the Khronos glTF-Validator"
    checked = subprocess.run([node, str(ROOT / "tests" / "python" / "gltf_validator.js"), str(out)], capture_output=True, text=True, timeout=120)
    assert checked.returncode == 0, checked.stderr
    report = json.loads(checked.stdout)
    assert report["numErrors"] == 0, report["messages"]
