"""Reading glTF 2.0 files: the JSON, the buffers and the accessors' arrays.

:func:`read_gltf` reads a ``.gltf`` (JSON, buffers in files next to it or in
``data:`` URIs) or a ``.glb`` (a 12-byte header, a JSON chunk and a BIN chunk)
and checks what the rest of the importer relies on: the GLB header and chunk
lengths against the file's size, every buffer present at its ``byteLength``,
every accessor inside its buffer view.  Whatever is wrong is one
:class:`~mvpt.errors.MvptError` naming the file and what is wrong (glTF 2.0
specification, sections 3.6 "Binary data storage" and 4.4 "GLB file format").
"""

from __future__ import annotations

import base64
import json
import struct
import urllib.parse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MvptError

GLB_MAGIC = 0x46546C67  # "glTF"
CHUNK_JSON, CHUNK_BIN = 0x4E4F534A, 0x004E4942
#: componentType -> little-endian NumPy dtype (spec 3.6.2.2).
COMPONENT_TYPES = {
    5120: np.dtype("<i1"),
    5121: np.dtype("<u1"),
    5122: np.dtype("<i2"),
    5123: np.dtype("<u2"),
    5125: np.dtype("<u4"),
    5126: np.dtype("<f4"),
}
#: accessor type -> components per element.
ELEMENT_SIZES = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


@dataclass
class GltfFile:
    """A glTF document: its JSON (``doc``) and its buffers' bytes, with checked access."""

    path: Path
    doc: dict
    buffers: list[bytes]

    def error(self, message: str) -> MvptError:
        return MvptError(message, source=str(self.path))

    def items(self, kind: str) -> list:
        """The top-level array ``kind`` ("nodes", "meshes", ...), [] if absent."""
        value = self.doc.get(kind, [])
        if not isinstance(value, list):
            raise self.error(f"'{kind}' must be an array")
        return value

    def item(self, kind: str, index, where: str) -> dict:
        """``doc[kind][index]``; an index out of range is an error naming ``where``."""
        array = self.items(kind)
        if not isinstance(index, int) or not 0 <= index < len(array):
            raise self.error(f"{where} refers to {kind}[{index}], which does not exist")
        value = array[index]
        if not isinstance(value, dict):
            raise self.error(f"{kind}[{index}] must be an object")
        return value

    def accessor(self, index: int, where: str) -> np.ndarray:
        """Accessor ``index`` as an array (count, components), float32 where the
        accessor is normalised or float, else its integer type; sparse values applied."""
        acc = self.item("accessors", index, where)
        here = f"accessors[{index}]"
        dtype = COMPONENT_TYPES.get(acc.get("componentType"))
        size = ELEMENT_SIZES.get(acc.get("type"))
        count = acc.get("count")
        if dtype is None or size is None or not isinstance(count, int) or count < 0:
            raise self.error(f"{here} has a bad componentType, type or count")
        if "bufferView" in acc:
            data = self._view_elements(
                acc["bufferView"], acc.get("byteOffset", 0), count, size, dtype, here
            )
        else:
            data = np.zeros((count, size), dtype)
        if "sparse" in acc:
            data = data.copy()
            sparse = acc["sparse"]
            n = sparse.get("count", 0)
            ind, val = sparse.get("indices", {}), sparse.get("values", {})
            idx_type = COMPONENT_TYPES.get(ind.get("componentType"))
            if idx_type is None or "bufferView" not in ind or "bufferView" not in val:
                raise self.error(f"{here}.sparse is incomplete")
            rows = self._view_elements(
                ind["bufferView"], ind.get("byteOffset", 0), n, 1, idx_type, f"{here}.sparse"
            )[:, 0].astype(np.int64)
            if n and (rows.min() < 0 or rows.max() >= count):
                raise self.error(f"{here}.sparse has indices outside the accessor's {count}")
            data[rows] = self._view_elements(
                val["bufferView"], val.get("byteOffset", 0), n, size, dtype, f"{here}.sparse"
            )
        if acc.get("normalized", False) or dtype.kind == "f":
            return _normalised(data)
        return data

    def _view_elements(
        self, view_index, offset: int, count: int, size: int, dtype: np.dtype, where: str
    ) -> np.ndarray:
        """``count`` elements of ``size`` components from a buffer view, stride applied."""
        view = self.item("bufferViews", view_index, where)
        buffer = self.buffers[self._buffer_index(view, view_index)]
        start = view.get("byteOffset", 0) + offset
        element = size * dtype.itemsize
        stride = view.get("byteStride") or element
        end = start + (stride * (count - 1) + element if count else 0)
        view_end = view.get("byteOffset", 0) + view.get("byteLength", 0)
        if end > view_end or end > len(buffer) or start < 0:
            raise self.error(
                f"{where} reads bytes {start}..{end} of bufferViews[{view_index}], which "
                f"ends at byte {min(view_end, len(buffer))} (truncated or malformed file)"
            )
        if count == 0:
            return np.zeros((0, size), dtype)
        out = np.ndarray(
            (count, size), dtype, buffer=buffer, offset=start, strides=(stride, dtype.itemsize)
        )
        return out.copy()

    def _buffer_index(self, view: dict, view_index: int) -> int:
        b = view.get("buffer")
        if not isinstance(b, int) or not 0 <= b < len(self.buffers):
            raise self.error(f"bufferViews[{view_index}] refers to buffer {b}, which is not there")
        return b

    def view_bytes(self, view_index: int, where: str) -> bytes:
        """The bytes of a buffer view (embedded images)."""
        view = self.item("bufferViews", view_index, where)
        buffer = self.buffers[self._buffer_index(view, view_index)]
        start = view.get("byteOffset", 0)
        end = start + view.get("byteLength", 0)
        if end > len(buffer):
            raise self.error(f"{where}: bufferViews[{view_index}] runs past its buffer's end")
        return buffer[start:end]

    def uri_bytes(self, uri: str, what: str) -> bytes:
        """The bytes of a ``data:`` URI or of a file relative to the glTF file."""
        if uri.startswith("data:"):
            head, _, body = uri.partition(",")
            try:
                if head.endswith(";base64"):
                    return base64.b64decode(body, validate=True)
                return urllib.parse.unquote_to_bytes(body)
            except ValueError:
                raise self.error(f"{what} has a malformed data: URI") from None
        name = urllib.parse.unquote(uri)
        file = (self.path.parent / name).resolve()
        try:
            return file.read_bytes()
        except FileNotFoundError:
            raise self.error(
                f"{what} needs file {name!r}, which does not exist (looked for {file}; "
                "relative paths resolve from the glTF file's folder)"
            ) from None
        except OSError as e:
            raise self.error(f"{what} needs file {file}, which cannot be read: {e.strerror}") from e


def _normalised(data: np.ndarray) -> np.ndarray:
    """Float32 values; normalised integers mapped to [0, 1] or [-1, 1] (spec 3.11)."""
    if data.dtype.kind == "f":
        return data.astype(np.float32, copy=False)
    info = np.iinfo(data.dtype)
    out = data.astype(np.float32) / np.float32(info.max)
    return np.maximum(out, -1.0) if info.min < 0 else out


def read_gltf(path: Path) -> GltfFile:
    """Read and check a ``.gltf`` or ``.glb`` file (its buffers loaded)."""
    try:
        raw = path.read_bytes()
    except OSError as e:
        raise MvptError(f"cannot read the file: {e.strerror}", source=str(path)) from None
    binary = None
    if path.suffix.lower() == ".glb" or raw[:4] == b"glTF":
        text, binary = _glb_chunks(path, raw)
    else:
        text = raw
    try:
        doc = json.loads(text.decode("utf-8"))
    except UnicodeDecodeError:
        raise MvptError("the glTF JSON is not UTF-8 text", source=str(path)) from None
    except json.JSONDecodeError as e:
        where = f"{path}:{e.lineno}" if binary is None else str(path)
        raise MvptError(f"not valid glTF JSON: {e.msg} (column {e.colno})", source=where) from None
    if not isinstance(doc, dict):
        raise MvptError("not a glTF document (the JSON is not an object)", source=str(path))
    version = str((doc.get("asset") or {}).get("version", ""))
    if not version.startswith("2"):
        raise MvptError(
            f"asset.version is {version or 'missing'!r}; mvpt reads glTF 2.0", source=str(path)
        )
    gltf = GltfFile(path, doc, [])
    for i, buf in enumerate(gltf.items("buffers")):
        what = f"buffers[{i}]"
        if "uri" in buf:
            data = gltf.uri_bytes(buf["uri"], what)
        elif i == 0 and binary is not None:
            data = binary
        else:
            raise gltf.error(f"{what} has no uri and the file has no binary chunk")
        length = buf.get("byteLength", 0)
        if len(data) < length:
            raise gltf.error(
                f"{what} has {len(data)} bytes but byteLength {length} (a truncated file?)"
            )
        gltf.buffers.append(data)
    return gltf


def _glb_chunks(path: Path, raw: bytes) -> tuple[bytes, bytes | None]:
    """The JSON and BIN chunks of a GLB file, its lengths checked (spec 4.4)."""

    def bad(message: str) -> MvptError:
        return MvptError(message, source=str(path))

    if len(raw) < 20:
        raise bad(f"truncated: {len(raw)} bytes, shorter than a GLB header and its JSON chunk")
    magic, version, length = struct.unpack_from("<III", raw, 0)
    if magic != GLB_MAGIC:
        raise bad("not a binary glTF file (it does not start with 'glTF')")
    if version != 2:
        raise bad(f"GLB version {version}; mvpt reads glTF 2.0")
    if length > len(raw):
        raise bad(f"truncated: the GLB header says {length} bytes, the file has {len(raw)}")
    chunks, offset = [], 12
    while offset < length:
        if offset + 8 > length:
            raise bad(f"truncated: a chunk header at byte {offset} runs past the end")
        size, kind = struct.unpack_from("<II", raw, offset)
        if offset + 8 + size > length:
            raise bad(
                f"truncated: a chunk of {size} bytes at byte {offset} runs past the end "
                f"({length} bytes)"
            )
        chunks.append((kind, raw[offset + 8 : offset + 8 + size]))
        offset += 8 + size
    if not chunks or chunks[0][0] != CHUNK_JSON:
        raise bad("malformed GLB: the first chunk is not JSON")
    binary = next((data for kind, data in chunks[1:] if kind == CHUNK_BIN), None)
    return chunks[0][1], binary
