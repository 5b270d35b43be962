"""USD stages made with pxr for the USD importer's tests (mvpt.scene.usd)."""

from __future__ import annotations

from pxr import Sdf, Usd, UsdGeom, UsdLux, UsdShade

#: A unit cube's corners (point index = 4x + 2y + z) and faces, counter-clockwise outside.
CUBE_POINTS = [(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]
CUBE_QUADS = [[0, 1, 3, 2], [4, 6, 7, 5], [0, 4, 5, 1], [2, 3, 7, 6], [0, 2, 6, 4], [1, 5, 7, 3]]


def new_stage(path, up: str = "Y", per_second: float = 24.0) -> Usd.Stage:
    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.SetStageUpAxis(stage, up)
    stage.SetTimeCodesPerSecond(per_second)
    return stage


def mesh(stage, path: str, points, faces, scheme: str = "none") -> UsdGeom.Mesh:
    m = UsdGeom.Mesh.Define(stage, path)
    m.CreatePointsAttr(points)
    m.CreateFaceVertexCountsAttr([len(f) for f in faces])
    m.CreateFaceVertexIndicesAttr([i for f in faces for i in f])
    m.CreateSubdivisionSchemeAttr(scheme)
    return m


def cube(stage, path: str) -> UsdGeom.Mesh:
    return mesh(stage, path, CUBE_POINTS, CUBE_QUADS)


def preview_material(stage, path: str, **inputs) -> tuple[UsdShade.Material, UsdShade.Shader]:
    """A material with a UsdPreviewSurface; ``inputs``: name -> float or 3-tuple."""
    material = UsdShade.Material.Define(stage, path)
    shader = UsdShade.Shader.Define(stage, f"{path}/Surface")
    shader.CreateIdAttr("UsdPreviewSurface")
    for name, value in inputs.items():
        kind = Sdf.ValueTypeNames.Color3f if isinstance(value, tuple) else Sdf.ValueTypeNames.Float
        if name in ("useSpecularWorkflow",):
            kind = Sdf.ValueTypeNames.Int
        if name in ("opacityMode",):
            kind = Sdf.ValueTypeNames.Token
        shader.CreateInput(name, kind).Set(value)
    material.CreateSurfaceOutput().ConnectToSource(shader.ConnectableAPI(), "surface")
    return material, shader


def bind(prim_or_schema, material: UsdShade.Material) -> None:
    prim = prim_or_schema.GetPrim() if hasattr(prim_or_schema, "GetPrim") else prim_or_schema
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(material)


def texture(stage, path: str, file: str, varname: str = "st", **inputs) -> UsdShade.Shader:
    """A UsdUVTexture reading ``file`` at primvar ``varname``."""
    tex = UsdShade.Shader.Define(stage, path)
    tex.CreateIdAttr("UsdUVTexture")
    tex.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(file)
    for name, value in inputs.items():
        kind = Sdf.ValueTypeNames.Token if isinstance(value, str) else Sdf.ValueTypeNames.Float4
        tex.CreateInput(name, kind).Set(value)
    reader = UsdShade.Shader.Define(stage, f"{path}_st")
    reader.CreateIdAttr("UsdPrimvarReader_float2")
    reader.CreateInput("varname", Sdf.ValueTypeNames.Token).Set(varname)
    tex.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(
        reader.ConnectableAPI(), "result"
    )
    return tex


def connect(shader: UsdShade.Shader, name: str, tex: UsdShade.Shader, output: str) -> None:
    kind = Sdf.ValueTypeNames.Color3f if output == "rgb" else Sdf.ValueTypeNames.Float
    if name == "normal":
        kind = Sdf.ValueTypeNames.Normal3f
    shader.CreateInput(name, kind).ConnectToSource(tex.ConnectableAPI(), output)


def rect_light(stage, path: str, width: float, height: float, **inputs) -> UsdLux.RectLight:
    light = UsdLux.RectLight.Define(stage, path)
    light.CreateWidthAttr(width)
    light.CreateHeightAttr(height)
    _light_inputs(light, inputs)
    return light


def _light_inputs(light, inputs: dict) -> None:
    """Set inputs through the light's schema, else its LightAPI (intensity, ...)."""
    for name, value in inputs.items():
        create = f"Create{name[0].upper()}{name[1:]}Attr"
        owner = light if hasattr(light, create) else light.LightAPI()
        getattr(owner, create)(value)


def light(stage, kind: str, path: str, **inputs):
    lt = getattr(UsdLux, kind).Define(stage, path)
    _light_inputs(lt, inputs)
    return lt


def camera(stage, path: str, translate=(0.0, 0.0, 5.0), rotate=(0.0, 0.0, 0.0), **attrs):
    cam = UsdGeom.Camera.Define(stage, path)
    api = UsdGeom.XformCommonAPI(cam)
    api.SetTranslate(translate)
    api.SetRotate(rotate)
    for name, value in attrs.items():
        getattr(cam, f"Create{name[0].upper()}{name[1:]}Attr")(value)
    return cam


def place(xformable, translate=None, rotate=None, scale=None) -> None:
    api = UsdGeom.XformCommonAPI(xformable)
    if translate is not None:
        api.SetTranslate(translate)
    if rotate is not None:
        api.SetRotate(rotate)
    if scale is not None:
        api.SetScale(scale)
