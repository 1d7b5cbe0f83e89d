"""Alembic archives as USD scene description and back, so that an Alembic asset goes through the same
asset flow as a USD one (skelcache/usd/asset.py): one schema in the middle, adapters at the edges.

Alembic -> USD (`archive_layer`): every IXform an Xform (its matrix per sample as one
xformOp:transform, `!resetXformStack!` where it does not inherit), every IPolyMesh and ISubD a Mesh
(points per sample, faces as stored with orientation leftHanded, Alembic's clockwise winding, the
way USD's own Alembic plugin maps it; uv as primvars:st with its indices and scope; N as normals;
velocities; face sets as GeomSubsets; a SubD's scheme and creases). Sample times in seconds become
time codes at the archive's frame rate: a uniform or cyclic sampling's cycle (3 samples per frame
give sub-frame codes), else the median step. Anything else (cameras, curves, points, arbitrary
geometry parameters) is named in the warnings and not carried.

USD -> Alembic (`write_archive`): the reverse for a baked stage: Xforms and Meshes with their
hierarchy, points, faces (wound clockwise), st, normals and GeomSubsets as face sets. Materials have
no Alembic form: their face sets keep the subsets' names.
"""

from __future__ import annotations

import functools
import os

import numpy as np

from ._native import SkelcacheError
from ._extras import explaining
from .alembic import _modules, _open, _reading, reverse_faces

_SCOPES = {"kVertexScope": "vertex", "kVaryingScope": "varying", "kFacevaryingScope": "faceVarying", "kUniformScope": "uniform", "kConstantScope": "constant"}


def _frame_rate(sampling, samples: int) -> float:
    """Frames per second of an Alembic time sampling: one frame per cycle of a uniform or cyclic
    sampling, else the median step between the samples."""
    kind = sampling.getTimeSamplingType()
    if kind.isUniform() or kind.isCyclic():
        step = float(kind.getTimePerCycle())
    else:
        times = np.array([sampling.getSampleTime(i) for i in range(samples)], dtype=np.float64)
        step = float(np.median(np.diff(times))) if samples > 1 else 1.0 / 24.0
    if not (np.isfinite(step) and step > 0):
        raise SkelcacheError(f"the time sampling has a step of {step} s; it must be positive")
    fps = 1.0 / step
    return float(round(fps)) if abs(fps - round(fps)) < 1e-6 else fps


def _code(seconds: float, fps: float) -> float:
    code = seconds * fps
    # Times are stored in seconds as doubles: 1001/24 s reads back as 1000.9999999999999.
    return float(round(code, 6))


def _sample_times(schema) -> list[float]:
    sampling = schema.getTimeSampling()
    return [float(sampling.getSampleTime(i)) for i in range(int(schema.getNumSamples()))]


def _selector(seconds: float):
    Abc, _ = _modules()
    # Boost.Python resolves ISampleSelector(int) to the time overload: select by each sample's time.
    return Abc.ISampleSelector(seconds, Abc.ISampleSelector.TimeIndexType.kNearIndex)


@functools.lru_cache(maxsize=4)
def _cached_layer(path: str, mtime: float):
    return _translate(path)


@explaining(_reading)
def archive_layer(path: str | os.PathLike[str]):
    """The archive at `path` as an anonymous USD layer and the warnings of what it does not carry;
    translated once per file version in a process (the reader and the rig writer both ask)."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise SkelcacheError(f"{path}: no such file")
    try:
        return _cached_layer(os.path.abspath(path), os.path.getmtime(path))
    except OSError as e:
        raise SkelcacheError(f"{path}: {e.strerror or e}") from None


def _translate(path: str):
    from pxr import Sdf, UsdGeom

    Abc, AbcGeom = _modules()
    archive = _open(path)
    warnings: list[str] = []
    layer = Sdf.Layer.CreateAnonymous(os.path.basename(path) + ".usda")
    try:
        fps = _archive_rate(archive)
        codes: list[float] = []
        with Sdf.ChangeBlock():
            for child in archive.getTop().children:
                _object(layer, layer.pseudoRoot, child, fps, codes, warnings, path)
            layer.timeCodesPerSecond = fps
            layer.framesPerSecond = fps
            if codes:
                layer.startTimeCode, layer.endTimeCode = min(codes), max(codes)
            tops = [c for c in layer.rootPrims]
            if len(tops) == 1:
                layer.defaultPrim = tops[0].name
            layer.pseudoRoot.SetInfo(UsdGeom.Tokens.upAxis, UsdGeom.Tokens.y)
    except RuntimeError as e:
        raise SkelcacheError(f"{path}: corrupt or truncated Alembic archive: {e}") from None
    return layer, warnings


def _archive_rate(archive) -> float:
    """The frame rate of the archive's first animated geometry (else its first animated xform)."""
    Abc, AbcGeom = _modules()
    found = []
    stack = [archive.getTop()]
    while stack:
        obj = stack.pop()
        md = obj.getMetaData()
        for kind in (AbcGeom.IPolyMesh, AbcGeom.ISubD, AbcGeom.IXform):
            if kind.matches(md):
                schema = kind(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()
                if schema.getNumSamples() > 1:
                    found.append((kind is AbcGeom.IXform, schema))
        stack.extend(reversed(list(obj.children)))
    if not found:
        return 24.0
    _, schema = sorted(found, key=lambda f: f[0])[0]
    return _frame_rate(schema.getTimeSampling(), int(schema.getNumSamples()))


def _identifier(name: str) -> str:
    from pxr import Tf

    return Tf.MakeValidIdentifier(name or "_")


def _object(layer, parent, obj, fps, codes, warnings, path) -> None:
    from pxr import Sdf

    Abc, AbcGeom = _modules()
    md = obj.getMetaData()
    name = _identifier(obj.getName())
    if AbcGeom.IFaceSet.matches(md):
        return  # a mesh's face set: a GeomSubset of its Mesh (_mesh)
    if AbcGeom.IXform.matches(md):
        spec = Sdf.PrimSpec(parent, name, Sdf.SpecifierDef, "Xform")
        _xform(layer, spec, AbcGeom.IXform(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema(), fps, codes)
    elif AbcGeom.IPolyMesh.matches(md) or AbcGeom.ISubD.matches(md):
        subd = AbcGeom.ISubD.matches(md)
        schema = (AbcGeom.ISubD if subd else AbcGeom.IPolyMesh)(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()
        spec = Sdf.PrimSpec(parent, name, Sdf.SpecifierDef, "Mesh")
        _mesh(layer, spec, schema, subd, fps, codes, warnings, path)
    else:
        spec = Sdf.PrimSpec(parent, name, Sdf.SpecifierDef, "Xform")
        warnings.append(f"{path}: {obj.getFullName()} is an Alembic {md.get('schema') or 'untyped'} object: only its place in the hierarchy is carried")
    for child in obj.children:
        _object(layer, spec, child, fps, codes, warnings, path)


def _attribute(spec, name, type_name, variability=None):
    from pxr import Sdf

    return Sdf.AttributeSpec(spec, name, type_name, variability if variability is not None else Sdf.VariabilityVarying)


def _xform(layer, spec, schema, fps, codes) -> None:
    from pxr import Gf, Sdf, Vt

    if schema.isConstantIdentity() and schema.getInheritsXforms():
        return
    attr = _attribute(spec, "xformOp:transform", Sdf.ValueTypeNames.Matrix4d)
    times = _sample_times(schema)
    for t in times:
        matrix = Gf.Matrix4d(*[[schema.getValue(_selector(t)).getMatrix()[i][j] for j in range(4)] for i in range(4)])
        if len(times) == 1:
            attr.default = matrix
        else:
            code = _code(t, fps)
            codes.append(code)
            layer.SetTimeSample(attr.path, code, matrix)
    order = ["xformOp:transform"] if schema.getInheritsXforms() else ["!resetXformStack!", "xformOp:transform"]
    _attribute(spec, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform).default = Vt.TokenArray(order)


def _mesh(layer, spec, schema, subd, fps, codes, warnings, path) -> None:
    from pxr import Sdf, UsdGeom, Vt

    _, AbcGeom = _modules()

    times = _sample_times(schema)
    if not times:
        return
    first = schema.getValue(_selector(times[0]))
    uniform = Sdf.VariabilityUniform
    _attribute(spec, "orientation", Sdf.ValueTypeNames.Token, uniform).default = UsdGeom.Tokens.leftHanded
    scheme = UsdGeom.Tokens.none
    if subd:
        scheme = {"catmull-clark": UsdGeom.Tokens.catmullClark, "loop": UsdGeom.Tokens.loop, "bilinear": UsdGeom.Tokens.bilinear}.get(str(first.getSubdivisionScheme()), UsdGeom.Tokens.catmullClark)
        for attr, getter, type_name in (("creaseIndices", "getCreaseIndices", Sdf.ValueTypeNames.IntArray), ("creaseLengths", "getCreaseLengths", Sdf.ValueTypeNames.IntArray),
                                        ("creaseSharpnesses", "getCreaseSharpnesses", Sdf.ValueTypeNames.FloatArray), ("cornerIndices", "getCornerIndices", Sdf.ValueTypeNames.IntArray),
                                        ("cornerSharpnesses", "getCornerSharpnesses", Sdf.ValueTypeNames.FloatArray)):
            values = np.asarray(getattr(first, getter)())
            if len(values):
                _attribute(spec, attr, type_name).default = (Vt.IntArray if type_name == Sdf.ValueTypeNames.IntArray else Vt.FloatArray).FromNumpy(values.astype(np.int32 if type_name == Sdf.ValueTypeNames.IntArray else np.float32))
    _attribute(spec, "subdivisionScheme", Sdf.ValueTypeNames.Token, uniform).default = scheme
    counts_attr = _attribute(spec, "faceVertexCounts", Sdf.ValueTypeNames.IntArray)
    indices_attr = _attribute(spec, "faceVertexIndices", Sdf.ValueTypeNames.IntArray)
    points_attr = _attribute(spec, "points", Sdf.ValueTypeNames.Point3fArray)
    # Faces that change are authored per sample, which the reader then names in a warning.
    changing = schema.getTopologyVariance() == AbcGeom.MeshTopologyVariance.kHeterogenousTopology
    for t in times:
        sample = first if t == times[0] else schema.getValue(_selector(t))
        points = Vt.Vec3fArray.FromNumpy(np.asarray(sample.getPositions(), dtype=np.float32).reshape(-1, 3))
        counts = Vt.IntArray.FromNumpy(np.asarray(sample.getFaceCounts(), dtype=np.int32))
        indices = Vt.IntArray.FromNumpy(np.asarray(sample.getFaceIndices(), dtype=np.int32))
        if len(times) == 1:
            points_attr.default, counts_attr.default, indices_attr.default = points, counts, indices
            continue
        code = _code(t, fps)
        codes.append(code)
        layer.SetTimeSample(points_attr.path, code, points)
        if t == times[0]:
            counts_attr.default, indices_attr.default = counts, indices
        elif changing:
            layer.SetTimeSample(counts_attr.path, code, counts)
            layer.SetTimeSample(indices_attr.path, code, indices)
    _geom_param(layer, spec, schema.getUVsParam(), "primvars:st", Sdf.ValueTypeNames.TexCoord2fArray, np.float32, 2, times, fps)
    if not subd:
        _geom_param(layer, spec, schema.getNormalsParam(), "normals", Sdf.ValueTypeNames.Normal3fArray, np.float32, 3, times, fps)
        velocities = schema.getVelocitiesProperty()
        if velocities.valid() and velocities.getNumSamples():
            attr = _attribute(spec, "velocities", Sdf.ValueTypeNames.Vector3fArray)
            for i in range(int(velocities.getNumSamples())):
                value = Vt.Vec3fArray.FromNumpy(np.asarray(velocities.getValue(_selector(times[min(i, len(times) - 1)])), dtype=np.float32).reshape(-1, 3))
                layer.SetTimeSample(attr.path, _code(times[min(i, len(times) - 1)], fps), value)
    for name in schema.getFaceSetNames():
        face_set = schema.getFaceSet(name).getSchema()
        faces = np.asarray(face_set.getValue(_selector(times[0])).getFaces(), dtype=np.int32)
        subset = Sdf.PrimSpec(spec, _identifier(name), Sdf.SpecifierDef, "GeomSubset")
        _attribute(subset, "elementType", Sdf.ValueTypeNames.Token, uniform).default = "face"
        _attribute(subset, "familyName", Sdf.ValueTypeNames.Token, uniform).default = "materialBind"
        _attribute(subset, "indices", Sdf.ValueTypeNames.IntArray).default = Vt.IntArray.FromNumpy(faces)
    arbitrary = schema.getArbGeomParams()
    if arbitrary.valid() and arbitrary.getNumProperties():
        names = ", ".join(arbitrary.getPropertyHeader(i).getName() for i in range(arbitrary.getNumProperties()))
        warnings.append(f"{path}: {spec.path}'s arbitrary geometry parameters ({names}) are not carried")


def _geom_param(layer, spec, param, name, type_name, dtype, width, times, fps) -> None:
    """An Alembic geometry parameter (uv, N) as a primvar-style attribute with its interpolation
    and, when indexed, its indices: one value when every sample holds the same (writers often
    repeat an unchanging uv per sample), else one per sample."""
    from pxr import Sdf, UsdGeom, Vt

    if not param.valid() or not param.getNumSamples():
        return
    array = Vt.Vec2fArray if width == 2 else Vt.Vec3fArray
    indexed = param.isIndexed() and name.startswith("primvars:")
    samples = []
    for t in times[:1] if param.isConstant() else times:
        sample = param.getIndexedValue(_selector(t)) if indexed else param.getExpandedValue(_selector(t))
        values = np.array(sample.getVals(), dtype=dtype).reshape(-1, width)
        indices = np.array(sample.getIndices(), dtype=np.int32) if indexed else None
        samples.append((t, values, indices))
    same = all(np.array_equal(v, samples[0][1]) and (i is None or np.array_equal(i, samples[0][2])) for _, v, i in samples[1:])
    attr = _attribute(spec, name, type_name)
    attr.SetInfo(UsdGeom.Tokens.interpolation, _SCOPES.get(str(param.getScope()).split(".")[-1], "faceVarying"))
    index_attr = _attribute(spec, name + ":indices", Sdf.ValueTypeNames.IntArray) if indexed else None
    for t, values, indices in samples[:1] if same else samples:
        if same:
            attr.default = array.FromNumpy(values)
            if index_attr is not None:
                index_attr.default = Vt.IntArray.FromNumpy(indices)
        else:
            layer.SetTimeSample(attr.path, _code(t, fps), array.FromNumpy(values))
            if index_attr is not None:
                layer.SetTimeSample(index_attr.path, _code(t, fps), Vt.IntArray.FromNumpy(indices))


# ---------------------------------------------------------------------------------------------
# USD -> Alembic


def imath_array(kind, values):
    """An imath array of `kind` holding `values`. Most imath arrays expose a writable numpy view;
    UnsignedIntArray's numpy form is a copy, so it is filled element by element."""
    import imath

    array = kind(len(values))
    if kind is imath.UnsignedIntArray:
        for k, v in enumerate(values):
            array[k] = int(v)
    else:
        np.asarray(array)[:] = values
    return array


def write_archive(stage, path: str, times: list[float]) -> None:
    """Writes the Xforms and Meshes of `stage` (a baked asset) as the Ogawa archive `path` (a
    temporary the caller renames), sampled at `times` (time codes) where a prim's data varies."""
    import imath
    from alembic3d import AbcCoreAbstract
    from pxr import Usd, UsdGeom

    Abc, AbcGeom = _modules()
    tcps = stage.GetTimeCodesPerSecond()
    seconds = [t / tcps for t in times]
    archive = Abc.OArchive(path)
    if len(seconds) > 1 and np.allclose(np.diff(seconds), seconds[1] - seconds[0], rtol=1e-9, atol=0):
        sampling = AbcCoreAbstract.TimeSampling(seconds[1] - seconds[0], seconds[0])
    else:
        vector = AbcCoreAbstract.TimeVector()
        for s in seconds:
            vector.append(s)
        sampling = AbcCoreAbstract.TimeSampling(AbcCoreAbstract.TimeSamplingType(AbcCoreAbstract.AcyclicFlag.kAcyclic), vector)
    index = archive.addTimeSampling(sampling)
    objects = []  # kept alive until the archive is written

    def visit(prim, parent):
        if prim.IsA(UsdGeom.Mesh):
            objects.append(_write_mesh(prim, parent, index, times))
            node = objects[-1]
        elif prim.IsA(UsdGeom.Xformable) or prim.GetTypeName() in ("", "Scope"):
            # Looks and other groups without geometry have no Alembic form; Xforms (locators) do.
            if not prim.IsA(UsdGeom.Xformable) and not any(p.IsA(UsdGeom.Mesh) for p in Usd.PrimRange(prim)):
                return
            node = AbcGeom.OXform(parent, prim.GetName(), index)
            objects.append(node)
            xformable = UsdGeom.Xformable(prim)
            if xformable:
                varying = xformable.TransformMightBeTimeVarying()
                for t in times if varying else times[:1]:
                    m = np.asarray(xformable.GetLocalTransformation(Usd.TimeCode(t)), dtype=np.float64).reshape(4, 4)
                    sample = AbcGeom.XformSample()
                    sample.setMatrix(imath.M44d(*m.ravel().tolist()))
                    sample.setInheritsXforms(not xformable.GetResetXformStack())
                    node.getSchema().set(sample)
        else:
            return
        for child in prim.GetChildren():
            visit(child, node)

    for prim in stage.GetPseudoRoot().GetChildren():
        visit(prim, archive.getTop())
    objects.clear()  # the archive is finished when its last object and then itself are released
    del archive


def _write_mesh(prim, parent, index, times):
    import imath
    from pxr import Usd, UsdGeom

    Abc, AbcGeom = _modules()
    mesh = UsdGeom.Mesh(prim)
    node = AbcGeom.OPolyMesh(parent, prim.GetName(), index)
    schema = node.getSchema()
    counts = np.asarray(mesh.GetFaceVertexCountsAttr().Get(Usd.TimeCode.EarliestTime()), dtype=np.int32)
    indices = np.asarray(mesh.GetFaceVertexIndicesAttr().Get(Usd.TimeCode.EarliestTime()), dtype=np.int32)
    left = mesh.GetOrientationAttr().Get() == UsdGeom.Tokens.leftHanded
    # Alembic winds faces clockwise: a rightHanded mesh's faces are reversed, a leftHanded one's kept.
    clockwise = indices if left else reverse_faces(counts, indices).astype(np.int32)
    face_indices, face_counts = imath_array(imath.IntArray, clockwise), imath_array(imath.IntArray, counts)
    points_attr = mesh.GetPointsAttr()
    varying = points_attr.GetNumTimeSamples() > 1
    st = UsdGeom.PrimvarsAPI(prim).GetPrimvar("st")
    # Normals where the mesh still has them (a carried mesh's: a deforming one's are dropped on
    # convert), in Alembic's winding: faceVarying values follow the faces' corners, reversed with them.
    normals = mesh.GetNormalsAttr()
    scopes = {"faceVarying": AbcGeom.GeometryScope.kFacevaryingScope, "vertex": AbcGeom.GeometryScope.kVertexScope, "varying": AbcGeom.GeometryScope.kVaryingScope}
    normal_scope = scopes.get(mesh.GetNormalsInterpolation()) if normals and normals.HasAuthoredValue() else None
    for k, t in enumerate(times if varying else times[:1]):
        points = np.asarray(points_attr.Get(t), dtype=np.float32).reshape(-1, 3)
        sample = AbcGeom.OPolyMeshSchemaSample(imath_array(imath.V3fArray, points), face_indices, face_counts)
        if normal_scope is not None:
            n = np.asarray(normals.Get(t), dtype=np.float32).reshape(-1, 3)
            if normal_scope == AbcGeom.GeometryScope.kFacevaryingScope and not left:
                n = n[reverse_faces(counts, np.arange(len(n)))]
            sample.setNormals(AbcGeom.ON3fGeomParamSample(imath_array(imath.V3fArray, n), normal_scope))
        if k == 0 and st and st.HasAuthoredValue():
            values = np.asarray(st.Get(), dtype=np.float32).reshape(-1, 2)
            scope = {"faceVarying": AbcGeom.GeometryScope.kFacevaryingScope, "vertex": AbcGeom.GeometryScope.kVertexScope}.get(st.GetInterpolation(), AbcGeom.GeometryScope.kFacevaryingScope)
            uv = AbcGeom.OV2fGeomParamSample(imath_array(imath.V2fArray, values), scope)
            if st.IsIndexed():
                uv.setIndices(imath_array(imath.UnsignedIntArray, np.asarray(st.GetIndices(), dtype=np.uint32)))
            sample.setUVs(uv)
        schema.set(sample)
    for subset in UsdGeom.Subset.GetAllGeomSubsets(mesh):
        face_set = schema.createFaceSet(subset.GetPrim().GetName()).getSchema()
        faces = AbcGeom.OFaceSetSchemaSample()
        faces.setFaces(imath_array(imath.IntArray, np.asarray(subset.GetIndicesAttr().Get(), dtype=np.int32)))
        face_set.set(faces)
    return node
