"""A production-shaped USD asset built with pxr from the built-in character, for the tests that take
an asset through convert and bake as a studio's cache would go:

    /Asset                Xform, kind component, a custom attribute, an animated translate
      Geo                 Xform with an animated rotation
        Body              Mesh, deforming: catmullClark with creases, faceVarying indexed st,
                          normals, displayColor, a custom primvar, userProperties, two GeomSubsets
                          bound to materials
        Shirt             Mesh, deforming (the character's skirt), leftHanded, its own material
        Eyes              Mesh, static, placed by an xformOp:translate
        Prop              Mesh, rigid: constant points moved by an animated xformOp
      Looks               Materials (UsdPreviewSurface)

Timing: timeCodesPerSecond 240, framesPerSecond 24, from frame 1001, with sub-frame samples (a
quarter frame either side of every frame, as motion blur samples them).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

TCPS, FPS, START_FRAME = 240.0, 24.0, 1001
STEP = TCPS / FPS


def sample_times(frames: int) -> list[float]:
    """Three samples per frame (a quarter frame before, on, after) for `frames` // 3 frames."""
    times = []
    for f in range(frames // 3):
        base = (START_FRAME + f) * STEP
        times += [base - STEP / 4, base, base + STEP / 4]
    return times


def components(vertex_count: int, counts, indices) -> np.ndarray:
    """The connected component of each vertex (union-find over the faces' edges)."""
    parent = np.arange(vertex_count)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    start = 0
    for n in counts:
        face = indices[start:start + n]
        for a, b in zip(face, np.roll(face, 1)):
            ra, rb = find(a), find(b)
            if ra != rb:
                parent[ra] = rb
        start += n
    return np.array([find(i) for i in range(vertex_count)])


def _submesh(vertices: np.ndarray, counts, indices):
    """The faces whose vertices are all in `vertices` (sorted), reindexed."""
    remap = -np.ones(int(indices.max()) + 1, dtype=np.int64)
    remap[vertices] = np.arange(len(vertices))
    out_counts, out_indices = [], []
    start = 0
    for n in counts:
        face = indices[start:start + n]
        if (remap[face] >= 0).all():
            out_counts.append(n)
            out_indices.extend(remap[face])
        start += n
    return np.asarray(out_counts, dtype=np.int32), np.asarray(out_indices, dtype=np.int32)


def _cube(centre, size):
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * size / 2 + centre
    faces = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]
    return corners, np.full(6, 4, dtype=np.int32), np.asarray(faces, dtype=np.int32).ravel()


def parent_transforms(times):
    """The animated transforms of /Asset (a translate) and /Geo (a rotation about Y), per time."""
    s = np.asarray([(t - times[0]) / (times[-1] - times[0]) for t in times])
    asset_translate = np.stack([0.3 * s, 0.0 * s, -0.2 * s], axis=1)
    geo_rotate = 25.0 * np.sin(2 * np.pi * s)
    return asset_translate, geo_rotate


def character_parts(synth_dir: Path):
    """The synth character of `synth_dir` (character.pc2 and .obj): its positions (F, V, 3) over a
    multiple of 3 frames, its faces, and its vertices split into the Shirt (the skirt: the largest
    connected piece under half the mesh) and the Body (the rest)."""
    import skelcache

    anim = skelcache.read(str(synth_dir / "character.pc2"), topology=str(synth_dir / "character.obj"))
    samples = 3 * (len(anim["positions"]) // 3)
    positions = np.asarray(anim["positions"], dtype=np.float64)[:samples]
    counts = np.asarray(anim["face_vertex_counts"])
    indices = np.asarray(anim["face_vertex_indices"])
    labels = components(positions.shape[1], counts, indices)
    sizes = {c: int((labels == c).sum()) for c in set(labels.tolist())}
    skirt = max(sizes, key=lambda c: (sizes[c] if sizes[c] < positions.shape[1] / 2 else -1, c))
    return positions, counts, indices, {"Body": np.flatnonzero(labels != skirt), "Shirt": np.flatnonzero(labels == skirt)}


def build_asset(path: Path, synth_dir: Path) -> dict:
    """Writes the asset to `path` from the synth character in `synth_dir` (character.pc2 and .obj);
    returns what was authored: the mesh paths, the sample times, each mesh's world points per time."""
    from pxr import Gf, Kind, Sdf, Usd, UsdGeom, UsdShade, Vt

    positions, counts, indices, parts = character_parts(synth_dir)
    samples = len(positions)
    body_vertices, shirt_vertices = parts["Body"], parts["Shirt"]
    times = sample_times(samples)
    asset_translate, geo_rotate = parent_transforms(times)

    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(TCPS)
    stage.SetFramesPerSecond(FPS)
    stage.SetStartTimeCode(times[0])
    stage.SetEndTimeCode(times[-1])
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 0.01)
    asset = UsdGeom.Xform.Define(stage, "/Asset")
    stage.SetDefaultPrim(asset.GetPrim())
    Usd.ModelAPI(asset.GetPrim()).SetKind(Kind.Tokens.component)
    asset.GetPrim().CreateAttribute("studio:assetVersion", Sdf.ValueTypeNames.String, custom=True).Set("v012")
    asset.GetPrim().SetCustomDataByKey("studio:owner", "cfx")
    translate = asset.AddTranslateOp()
    geo = UsdGeom.Xform.Define(stage, "/Asset/Geo")
    rotate = geo.AddRotateYOp()
    for k, t in enumerate(times):
        translate.Set(Gf.Vec3d(*asset_translate[k]), t)
        rotate.Set(float(geo_rotate[k]), t)

    looks = UsdGeom.Scope.Define(stage, "/Asset/Looks")
    materials = {}
    for name, colour in (("Skin", (0.8, 0.6, 0.5)), ("Cloth", (0.2, 0.3, 0.7)), ("Eye", (0.9, 0.9, 0.9))):
        material = UsdShade.Material.Define(stage, f"/Asset/Looks/{name}")
        shader = UsdShade.Shader.Define(stage, f"/Asset/Looks/{name}/Surface")
        shader.CreateIdAttr("UsdPreviewSurface")
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*colour))
        material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
        materials[name] = material
    del looks

    rng = np.random.default_rng(7)
    # The points each Mesh holds, in its own space: the character's (world) points through the
    # inverse of the parents' transforms, so that the world points are the character's.
    cache_inverse = []
    xform_cache = UsdGeom.XformCache()
    for t in times:
        xform_cache.SetTime(Usd.TimeCode(t))
        cache_inverse.append(np.asarray(xform_cache.GetLocalToWorldTransform(geo.GetPrim()), dtype=np.float64).reshape(4, 4))

    def to_local(world, k):
        inv = np.linalg.inv(cache_inverse[k])
        return world @ inv[:3, :3] + inv[3, :3]

    def deforming(name, vertices, left_handed):
        mesh = UsdGeom.Mesh.Define(stage, f"/Asset/Geo/{name}")
        c, i = _submesh(vertices, counts, indices)
        if left_handed:
            # The same surface wound the other way round: leftHanded keeps it facing out.
            start = 0
            i = i.copy()
            for n in c:
                i[start + 1:start + n] = i[start + 1:start + n][::-1]
                start += n
            mesh.CreateOrientationAttr(UsdGeom.Tokens.leftHanded)
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(c))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(i))
        points = mesh.CreatePointsAttr()
        extent = mesh.CreateExtentAttr()
        normals = mesh.CreateNormalsAttr()
        mesh.SetNormalsInterpolation(UsdGeom.Tokens.vertex)
        for k, t in enumerate(times):
            local = to_local(positions[k][vertices], k).astype(np.float32)
            points.Set(Vt.Vec3fArray.FromNumpy(local), t)
            extent.Set(Vt.Vec3fArray.FromNumpy(np.stack([local.min(0), local.max(0)])), t)
            normals.Set(Vt.Vec3fArray.FromNumpy(np.tile(np.float32([0, 1, 0]), (len(vertices), 1))), t)
        api = UsdGeom.PrimvarsAPI(mesh)
        corners = len(i)
        st = api.CreatePrimvar("st", Sdf.ValueTypeNames.TexCoord2fArray, UsdGeom.Tokens.faceVarying)
        uv_values = rng.random((corners // 2 + 1, 2)).astype(np.float32)
        st.Set(Vt.Vec2fArray.FromNumpy(uv_values))
        st.SetIndices(Vt.IntArray.FromNumpy(rng.integers(0, len(uv_values), corners).astype(np.int32)))
        api.CreatePrimvar("displayColor", Sdf.ValueTypeNames.Color3fArray, UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(0.7, 0.5, 0.4)]))
        api.CreatePrimvar("studio:mask", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.vertex).Set(Vt.FloatArray.FromNumpy(rng.random(len(vertices)).astype(np.float32)))
        mesh.GetPrim().CreateAttribute("userProperties:department", Sdf.ValueTypeNames.String, custom=True).Set("cfx")
        return mesh, c

    body, body_counts = deforming("Body", body_vertices, left_handed=False)
    body.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.catmullClark)
    body.CreateCreaseIndicesAttr(Vt.IntArray([0, 1, 2]))
    body.CreateCreaseLengthsAttr(Vt.IntArray([3]))
    body.CreateCreaseSharpnessesAttr(Vt.FloatArray([4.0]))
    half = len(body_counts) // 2
    for name, faces in (("skin", range(half)), ("cloth", range(half, len(body_counts)))):
        subset = UsdGeom.Subset.Define(stage, f"/Asset/Geo/Body/{name}")
        subset.CreateElementTypeAttr(UsdGeom.Tokens.face)
        subset.CreateFamilyNameAttr(UsdShade.Tokens.materialBind)
        subset.CreateIndicesAttr(Vt.IntArray(list(faces)))
        UsdShade.MaterialBindingAPI.Apply(subset.GetPrim()).Bind(materials["Skin" if name == "skin" else "Cloth"])
    UsdGeom.Subset.SetFamilyType(body, UsdShade.Tokens.materialBind, UsdGeom.Tokens.nonOverlapping)
    shirt, _ = deforming("Shirt", shirt_vertices, left_handed=True)
    shirt.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    UsdShade.MaterialBindingAPI.Apply(shirt.GetPrim()).Bind(materials["Cloth"])

    head = positions[0][body_vertices][np.argmax(positions[0][body_vertices][:, 1])]
    corners, c, i = _cube(np.zeros(3), 0.04)
    eyes = UsdGeom.Mesh.Define(stage, "/Asset/Geo/Eyes")
    eyes.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(corners.astype(np.float32)))
    eyes.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(c))
    eyes.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(i))
    eyes.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([corners.min(0), corners.max(0)]).astype(np.float32)))
    eyes.AddTranslateOp().Set(Gf.Vec3d(*head.tolist()))
    UsdShade.MaterialBindingAPI.Apply(eyes.GetPrim()).Bind(materials["Eye"])
    prop = UsdGeom.Mesh.Define(stage, "/Asset/Geo/Prop")
    corners, c, i = _cube(np.array([0.4, 1.0, 0.0]), 0.1)
    prop.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(corners.astype(np.float32)))
    prop.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(c))
    prop.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(i))
    prop.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([corners.min(0), corners.max(0)]).astype(np.float32)))
    spin = prop.AddRotateZOp()
    for k, t in enumerate(times):
        spin.Set(float(3.0 * k), t)
    stage.GetRootLayer().Save()
    return {"times": times, "meshes": ["/Asset/Geo/Body", "/Asset/Geo/Shirt", "/Asset/Geo/Eyes", "/Asset/Geo/Prop"]}


def world_points(stage, mesh_path: str, time: float) -> np.ndarray:
    """A mesh's points at `time` in world space, as pxr composes them."""
    from pxr import Usd, UsdGeom

    prim = stage.GetPrimAtPath(mesh_path)
    points = np.asarray(UsdGeom.Mesh(prim).GetPointsAttr().Get(time), dtype=np.float64)
    m = np.asarray(UsdGeom.XformCache(Usd.TimeCode(time)).GetLocalToWorldTransform(prim), dtype=np.float64).reshape(4, 4)
    return points @ m[:3, :3] + m[3, :3]


# ---------------------------------------------------------------------------------------------
# The same asset as an Alembic archive, written with alembic3d directly.


def _imath(kind, values):
    array = kind(len(values))
    if kind.__name__ == "UnsignedIntArray":  # its numpy form is a copy, not a view
        for k, v in enumerate(values):
            array[k] = int(v)
    else:
        np.asarray(array)[:] = values
    return array


def build_alembic_asset(path: Path, synth_dir: Path) -> dict:
    """The asset's hierarchy as an Ogawa archive: /Asset (xform, animated translate) > Geo (xform,
    animated rotation) > Body and Shirt (deforming PolyMeshes with faceVarying indexed uv, N and a
    face set on the Body) and EyesXform > Eyes (static, placed by its xform). Cyclic sampling of
    three samples per frame at 24 fps from frame 1001 (the sub-frame samples of motion blur).
    Returns the sample times (seconds), the mesh names and each mesh's world points per sample."""
    import imath
    from alembic3d import Abc, AbcCoreAbstract, AbcGeom

    positions, counts, indices, parts = character_parts(synth_dir)
    samples = len(positions)
    frame = 1.0 / FPS
    seconds = []
    for f in range(samples // 3):
        base = (START_FRAME + f) * frame
        seconds += [base - frame / 4, base, base + frame / 4]
    asset_translate, geo_rotate = parent_transforms(seconds)

    def matrix(translate=(0, 0, 0), rotate_y=0.0):
        c, s = np.cos(np.radians(rotate_y)), np.sin(np.radians(rotate_y))
        m = np.eye(4)
        m[0, 0], m[0, 2], m[2, 0], m[2, 2] = c, -s, s, c  # row-vector: p' = p @ m
        m[3, :3] = translate
        return m

    asset_m = [matrix(translate=asset_translate[k]) for k in range(samples)]
    geo_m = [matrix(rotate_y=geo_rotate[k]) for k in range(samples)]
    rng = np.random.default_rng(11)
    archive = Abc.OArchive(str(path))
    sampling = archive.addTimeSampling(AbcCoreAbstract.TimeSampling(AbcCoreAbstract.TimeSamplingType(3, frame), _time_vector(AbcCoreAbstract, seconds[:3])))
    asset = AbcGeom.OXform(archive.getTop(), "Asset", sampling)
    geo = AbcGeom.OXform(asset, "Geo", sampling)
    for node, ms in ((asset, asset_m), (geo, geo_m)):
        for m in ms:
            sample = AbcGeom.XformSample()
            sample.setMatrix(imath.M44d(*m.ravel().tolist()))
            node.getSchema().set(sample)
    world = {}
    uvs = {}
    objects = [archive, asset, geo]
    for name, vertices in parts.items():
        c, i = _submesh(vertices, counts, indices)
        # Alembic winds faces clockwise.
        start, clockwise = 0, i.copy()
        for n in c:
            clockwise[start:start + n] = i[start:start + n][::-1]
            start += n
        mesh = AbcGeom.OPolyMesh(geo, name, sampling)
        objects.append(mesh)
        schema = mesh.getSchema()
        uv_values = rng.random((len(i) // 2 + 1, 2)).astype(np.float32)
        uv_indices = rng.integers(0, len(uv_values), len(i)).astype(np.uint32)
        uvs[name] = (uv_values, uv_indices)
        world[name] = []
        for k in range(samples):
            inverse = np.linalg.inv(geo_m[k] @ asset_m[k])
            local = (positions[k][vertices] @ inverse[:3, :3] + inverse[3, :3]).astype(np.float32)
            world[name].append(positions[k][vertices])
            uv = AbcGeom.OV2fGeomParamSample(_imath(imath.V2fArray, uv_values), AbcGeom.GeometryScope.kFacevaryingScope)
            uv.setIndices(_imath(imath.UnsignedIntArray, uv_indices))
            normals = AbcGeom.ON3fGeomParamSample(_imath(imath.V3fArray, np.tile(np.float32([0, 1, 0]), (len(i), 1))), AbcGeom.GeometryScope.kFacevaryingScope)
            schema.set(AbcGeom.OPolyMeshSchemaSample(_imath(imath.V3fArray, local), _imath(imath.IntArray, clockwise.astype(np.int32)), _imath(imath.IntArray, c.astype(np.int32)), uv, normals))
        if name == "Body":
            face_set = schema.createFaceSet("skin").getSchema()
            faces = AbcGeom.OFaceSetSchemaSample()
            faces.setFaces(_imath(imath.IntArray, np.arange(len(c) // 2, dtype=np.int32)))
            face_set.set(faces)
    head = positions[0][parts["Body"]][np.argmax(positions[0][parts["Body"]][:, 1])]
    eyes_xform = AbcGeom.OXform(geo, "EyesXform", sampling)
    sample = AbcGeom.XformSample()
    sample.setMatrix(imath.M44d(*matrix(translate=head).ravel().tolist()))
    eyes_xform.getSchema().set(sample)
    corners, c, i = _cube(np.zeros(3), 0.04)
    eyes = AbcGeom.OPolyMesh(eyes_xform, "Eyes", sampling)
    eye_normals = rng.normal(size=(len(i), 3)).astype(np.float32)
    eye_normals /= np.linalg.norm(eye_normals, axis=1, keepdims=True)
    eyes.getSchema().set(AbcGeom.OPolyMeshSchemaSample(_imath(imath.V3fArray, corners.astype(np.float32)), _imath(imath.IntArray, i[::-1].copy()), _imath(imath.IntArray, c),
                                                       AbcGeom.OV2fGeomParamSample(), AbcGeom.ON3fGeomParamSample(_imath(imath.V3fArray, eye_normals), AbcGeom.GeometryScope.kFacevaryingScope)))
    objects += [eyes_xform, eyes]
    del objects, archive, asset, geo, eyes, eyes_xform, mesh, schema
    return {"seconds": seconds, "world": world, "uvs": uvs}


def _time_vector(AbcCoreAbstract, values):
    vector = AbcCoreAbstract.TimeVector()
    for v in values:
        vector.append(v)
    return vector


def alembic_objects(path: Path) -> dict:
    """Every object of an archive by full name: its schema, and for a PolyMesh its world points per
    sample (its xforms' matrices composed), uv values and indices, and face sets; read with
    alembic3d alone."""
    from alembic3d import Abc, AbcGeom

    archive = Abc.IArchive(str(path))
    out = {}

    def select(t):
        return Abc.ISampleSelector(t, Abc.ISampleSelector.TimeIndexType.kNearIndex)

    def visit(obj, xforms):
        md = obj.getMetaData()
        entry = {"schema": md.get("schema")}
        if AbcGeom.IXform.matches(md):
            xforms = xforms + [AbcGeom.IXform(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()]
        if AbcGeom.IPolyMesh.matches(md):
            schema = AbcGeom.IPolyMesh(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()
            sampling = schema.getTimeSampling()
            times = [sampling.getSampleTime(k) for k in range(schema.getNumSamples())]
            entry["times"] = times
            entry["world"] = []
            for t in times:
                m = np.eye(4)
                for x in xforms:
                    local = np.array([[x.getValue(select(t)).getMatrix()[r][c] for c in range(4)] for r in range(4)])
                    m = local @ m
                p = np.asarray(schema.getValue(select(t)).getPositions(), dtype=np.float64)
                entry["world"].append(p @ m[:3, :3] + m[3, :3])
            uv = schema.getUVsParam()
            if uv.valid():
                value = uv.getIndexedValue(select(times[0]))
                indices = value.getIndices()
                entry["uv"] = (np.asarray(value.getVals(), dtype=np.float32).reshape(-1, 2), np.array([indices[k] for k in range(len(indices))], dtype=np.uint32))
            entry["face_sets"] = {n: np.asarray(schema.getFaceSet(n).getSchema().getValue().getFaces()) for n in schema.getFaceSetNames()}
            normals = schema.getNormalsParam()
            if normals.valid() and normals.getNumSamples():
                entry["normals"] = np.asarray(normals.getExpandedValue(select(times[0])).getVals(), dtype=np.float32).reshape(-1, 3)
            entry["faces"] = np.asarray(schema.getValue(select(times[0])).getFaceIndices())
        out[obj.getFullName()] = entry
        for child in obj.children:
            visit(child, xforms)

    for child in archive.getTop().children:
        visit(child, [])
    return out
