"""glTF files written in tests (and the glTF benchmark) with pygltflib.

:class:`GltfBuilder` collects the JSON as plain dicts and the binary data as
one buffer; :meth:`GltfBuilder.save` hands them to pygltflib, which writes the
``.glb`` framing or the ``.gltf`` with its buffer in a ``data:`` URI or a
``.bin`` file next to it, independently of mvpt's reader.
"""

from __future__ import annotations

import struct
import warnings
from pathlib import Path

import numpy as np

FLOAT, UINT32, UINT16 = 5126, 5125, 5123
TYPES = {1: "SCALAR", 2: "VEC2", 3: "VEC3", 4: "VEC4", 16: "MAT4"}


def box(size=(1.0, 1.0, 1.0)):
    """(positions, normals, indices) of an axis-aligned box centred at the origin,
    flat-shaded (24 vertices), faces wound counter-clockwise seen from outside."""
    h = np.asarray(size, dtype=np.float32) / 2
    pos, nrm, idx = [], [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            n = np.zeros(3, np.float32)
            n[axis] = sign
            u, v = np.roll(np.eye(3, dtype=np.float32), -axis - 1, axis=0)[:2]
            if sign < 0:
                u, v = v, u
            base = len(pos)
            for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                pos.append(n * h + a * u * h + b * v * h)
                nrm.append(n)
            idx += [base, base + 1, base + 2, base, base + 2, base + 3]
    return np.array(pos), np.array(nrm), np.array(idx, np.uint32)


def quad(width=1.0, height=1.0):
    """(positions, normals, uvs, indices) of a quad in the z = 0 plane facing +Z;
    UV (0, 0) at its top-left corner (x = -w/2, y = +h/2), as glTF's images."""
    w, h = width / 2, height / 2
    pos = np.array([[-w, h, 0], [w, h, 0], [w, -h, 0], [-w, -h, 0]], np.float32)
    nrm = np.tile(np.array([0, 0, 1], np.float32), (4, 1))
    uv = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], np.float32)
    return pos, nrm, uv, np.array([0, 2, 1, 0, 3, 2], np.uint32)


class GltfBuilder:
    """A glTF document built up item by item; indices returned as glTF's."""

    def __init__(self) -> None:
        self.doc: dict = {"asset": {"version": "2.0", "generator": "mvpt tests"}}
        self.blob = bytearray()

    def _add(self, kind: str, item: dict) -> int:
        self.doc.setdefault(kind, []).append(item)
        return len(self.doc[kind]) - 1

    def accessor(self, array, component: int = FLOAT, target: int | None = None) -> int:
        """An accessor (and buffer view) of ``array`` (N, C) or (N,)."""
        dtype = {FLOAT: "<f4", UINT32: "<u4", UINT16: "<u2"}[component]
        a = np.asarray(array).astype(dtype)
        a2 = a.reshape(len(a), -1)
        while len(self.blob) % 4:
            self.blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": a.nbytes}
        if target is not None:
            view["target"] = target
        self.blob += a.tobytes()
        acc = {
            "bufferView": self._add("bufferViews", view),
            "componentType": component,
            "count": len(a2),
            "type": TYPES[a2.shape[1]],
        }
        if component == FLOAT and a2.shape[1] == 3:
            acc["min"], acc["max"] = a2.min(0).tolist(), a2.max(0).tolist()
        return self._add("accessors", acc)

    def mesh(
        self,
        positions,
        indices=None,
        normals=None,
        uvs=None,
        material: int | None = None,
        targets=None,
        joints=None,
        weights=None,
        name: str | None = None,
        mesh_weights=None,
    ) -> int:
        attrs = {"POSITION": self.accessor(positions)}
        if normals is not None:
            attrs["NORMAL"] = self.accessor(normals)
        if uvs is not None:
            attrs["TEXCOORD_0"] = self.accessor(uvs)
        if joints is not None:
            attrs["JOINTS_0"] = self.accessor(joints, UINT16)
            attrs["WEIGHTS_0"] = self.accessor(weights)
        prim: dict = {"attributes": attrs}
        if indices is not None:
            prim["indices"] = self.accessor(indices, UINT32)
        if material is not None:
            prim["material"] = material
        if targets is not None:
            prim["targets"] = [{"POSITION": self.accessor(t)} for t in targets]
        mesh: dict = {"primitives": [prim]}
        if name:
            mesh["name"] = name
        if mesh_weights is not None:
            mesh["weights"] = list(mesh_weights)
        return self._add("meshes", mesh)

    def material(self, **fields) -> int:
        return self._add("materials", fields)

    def image(self, rgba: np.ndarray) -> int:
        """A PNG image (uint8 RGBA array) embedded in the buffer, and a texture of it."""
        import io

        from PIL import Image

        data = io.BytesIO()
        Image.fromarray(np.asarray(rgba, np.uint8)).save(data, format="PNG")
        while len(self.blob) % 4:
            self.blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data.getvalue())}
        self.blob += data.getvalue()
        image = self._add(
            "images", {"bufferView": self._add("bufferViews", view), "mimeType": "image/png"}
        )
        sampler = self._add("samplers", {"magFilter": 9728, "minFilter": 9728})
        return self._add("textures", {"source": image, "sampler": sampler})

    def node(self, **fields) -> int:
        return self._add("nodes", fields)

    def camera(self, yfov: float, aspect: float | None = None, znear: float = 0.01) -> int:
        p = {"yfov": yfov, "znear": znear}
        if aspect is not None:
            p["aspectRatio"] = aspect
        return self._add("cameras", {"type": "perspective", "perspective": p})

    def light(self, **fields) -> int:
        ext = self.doc.setdefault("extensions", {}).setdefault("KHR_lights_punctual", {})
        ext.setdefault("lights", []).append(fields)
        self.use("KHR_lights_punctual")
        return len(ext["lights"]) - 1

    def use(self, extension: str) -> None:
        used = self.doc.setdefault("extensionsUsed", [])
        if extension not in used:
            used.append(extension)

    def animation(self, channels, name: str | None = None) -> int:
        """``channels``: (node, path, times, values, interpolation); values (K, C)
        ((3K, C) for CUBICSPLINE: in-tangent, value, out-tangent per key)."""
        anim: dict = {"channels": [], "samplers": []}
        if name:
            anim["name"] = name
        for node, path, times, values, interp in channels:
            s = len(anim["samplers"])
            anim["samplers"].append(
                {
                    "input": self.accessor(np.asarray(times, np.float32)),
                    "output": self.accessor(np.asarray(values, np.float32)),
                    "interpolation": interp,
                }
            )
            anim["channels"].append({"sampler": s, "target": {"node": node, "path": path}})
        return self._add("animations", anim)

    def scene(self, roots) -> None:
        self.doc["scenes"] = [{"nodes": list(roots)}]
        self.doc["scene"] = 0

    def save(self, path: Path, external_bin: bool = False) -> Path:
        """Write ``path`` (.glb, or .gltf with the buffer as a data: URI or a .bin file)."""
        import pygltflib

        path = Path(path)
        doc = dict(self.doc)
        doc["buffers"] = [{"byteLength": len(self.blob)}]
        if external_bin:
            bin_path = path.with_suffix(".bin")
            bin_path.write_bytes(bytes(self.blob))
            doc["buffers"][0]["uri"] = bin_path.name
        with warnings.catch_warnings():  # images in buffer views have no uri: not an error
            warnings.simplefilter("ignore", RuntimeWarning)
            gltf = pygltflib.GLTF2.from_dict(doc)
        if not external_bin:
            gltf.set_binary_blob(bytes(self.blob))
        if path.suffix == ".glb":
            gltf.save_binary(str(path))
        else:
            if not external_bin:
                gltf.convert_buffers(pygltflib.BufferFormat.DATAURI)
            gltf.save(str(path))
        return path


def glb_bytes(path: Path) -> bytes:
    """The raw bytes of a .glb (tests truncate them)."""
    data = Path(path).read_bytes()
    assert struct.unpack_from("<I", data, 0)[0] == 0x46546C67
    return data
