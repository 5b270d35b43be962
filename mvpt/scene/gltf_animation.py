"""glTF animation: samplers, node transforms over time, skinning and morph targets.

A glTF animation is a set of channels, each driving one node's translation,
rotation, scale or morph weights with a sampler (key times, values and an
interpolation: ``LINEAR``, ``STEP`` or ``CUBICSPLINE``; glTF 2.0
specification 3.11 and appendix C).  :class:`NodePoses` evaluates every
node's local and world matrix at a time t (the chosen animation's channels
over the nodes' own TRS), :func:`skinned` and :func:`morphed` the vertex
positions of deforming meshes:

* LINEAR: lerp, rotations slerped (the shorter arc);
* STEP: the value of the last key at or before t;
* CUBICSPLINE: the cubic Hermite spline of the keys' values v and in/out
  tangents a, b: with s = (t - t_k) / d, d = t_{k+1} - t_k,
  p(s) = (2s^3 - 3s^2 + 1) v_k + d (s^3 - 2s^2 + s) b_k + (-2s^3 + 3s^2) v_{k+1}
  + d (s^3 - s^2) a_{k+1}; rotations normalised;
* skinning: p = sum_j w_j (W_{joint j}(t) IBM_j) p_bind (the skinned node's
  own transform ignored, spec 3.7.3);
* morph targets: p = p_base + sum_i w_i(t) d_i (spec 3.7.2.2).

Every value holds outside the keys (the first key's before, the last key's after).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .animation import quaternion_matrix, slerp
from .gltf_data import GltfFile
from .importing import Fallbacks

INTERPOLATIONS = ("LINEAR", "STEP", "CUBICSPLINE")
TRS_PATHS = ("translation", "rotation", "scale")


@dataclass(frozen=True)
class Sampler:
    """One glTF animation sampler: key times, values (K, C), or (3K, C) for
    CUBICSPLINE (in-tangent, value, out-tangent per key), and its interpolation."""

    times: np.ndarray
    values: np.ndarray
    interpolation: str = "LINEAR"

    def at(self, t: float, rotation: bool = False) -> np.ndarray:
        """The sampled value at ``t`` (unit quaternion x, y, z, w for rotations)."""
        times, cubic = self.times, self.interpolation == "CUBICSPLINE"
        value = (lambda k: self.values[3 * k + 1]) if cubic else (lambda k: self.values[k])
        if t <= times[0]:
            return value(0).astype(np.float64)
        if t >= times[-1]:
            return value(len(times) - 1).astype(np.float64)
        k = int(np.searchsorted(times, t, side="right")) - 1
        v0, v1 = value(k).astype(np.float64), value(k + 1).astype(np.float64)
        if self.interpolation == "STEP":
            return v0
        d = float(times[k + 1] - times[k])
        s = (t - float(times[k])) / d
        if cubic:
            b0 = self.values[3 * k + 2].astype(np.float64)  # out-tangent of key k
            a1 = self.values[3 * (k + 1)].astype(np.float64)  # in-tangent of key k + 1
            s2, s3 = s * s, s * s * s
            p = (
                (2 * s3 - 3 * s2 + 1) * v0
                + d * (s3 - 2 * s2 + s) * b0
                + (-2 * s3 + 3 * s2) * v1
                + d * (s3 - s2) * a1
            )
            return p / np.linalg.norm(p) if rotation else p
        if rotation:
            return slerp(v0, v1, s)
        return (1.0 - s) * v0 + s * v1


def trs_matrix(translation, rotation, scale) -> np.ndarray:
    """M = T R S (spec 3.5.3)."""
    m = np.eye(4)
    w_first = np.roll(np.asarray(rotation, dtype=np.float64), 1)  # glTF's (x, y, z, w)
    m[:3, :3] = quaternion_matrix(w_first) * np.asarray(scale, dtype=np.float64)[None, :]
    m[:3, 3] = translation
    return m


@dataclass
class Clip:
    """The chosen animation: its channels' samplers by (node, path) and its time range."""

    name: str
    channels: dict[tuple[int, str], Sampler]
    start: float
    end: float

    @property
    def times(self) -> tuple[float, ...]:
        """All key times of the clip, increasing."""
        keys = np.unique(np.concatenate([s.times for s in self.channels.values()]))
        return tuple(float(t) for t in keys)


def animation_names(gltf: GltfFile) -> tuple[str, ...]:
    """The animations' names (``animationN`` for unnamed ones), in file order."""
    return tuple(a.get("name") or f"animation{i}" for i, a in enumerate(gltf.items("animations")))


def read_clip(gltf: GltfFile, name: str | None, fallbacks: Fallbacks) -> Clip | None:
    """The animation called ``name`` (None: the first), its samplers read and
    checked; None for a file without animations."""
    names = animation_names(gltf)
    if not names:
        if name is not None:
            raise gltf.error(f"has no animations, so there is no animation {name!r}")
        return None
    index = 0 if name is None else (names.index(name) if name in names else -1)
    if index < 0:
        raise gltf.error(f"has no animation {name!r}; its animations are {', '.join(names)}")
    anim = gltf.items("animations")[index]
    where = f"animations[{index}] '{names[index]}'"
    samplers = anim.get("samplers", [])
    channels: dict[tuple[int, str], Sampler] = {}
    for c, channel in enumerate(anim.get("channels", [])):
        target = channel.get("target", {})
        path, node = target.get("path"), target.get("node")
        if path not in (*TRS_PATHS, "weights") or node is None:
            fallbacks.add(f"animation channel on {path!r} not supported: ignored", where)
            continue
        s = channel.get("sampler")
        if not isinstance(s, int) or not 0 <= s < len(samplers):
            raise gltf.error(f"{where}.channels[{c}] refers to a sampler that does not exist")
        spec = samplers[s]
        interp = spec.get("interpolation", "LINEAR")
        if interp not in INTERPOLATIONS:
            raise gltf.error(f"{where}.samplers[{s}] has unknown interpolation {interp!r}")
        times = gltf.accessor(spec.get("input"), f"{where}.samplers[{s}].input")[:, 0]
        values = gltf.accessor(spec.get("output"), f"{where}.samplers[{s}].output")
        keys = len(times) * (3 if interp == "CUBICSPLINE" else 1)
        if len(times) == 0 or np.any(np.diff(times) <= 0):
            raise gltf.error(f"{where}.samplers[{s}]: key times must be given and increase")
        if path == "weights":
            if len(values) % keys:
                raise gltf.error(f"{where}.samplers[{s}]: weights do not divide into the keys")
            values = values.reshape(keys, -1)
        elif len(values) != keys:
            raise gltf.error(
                f"{where}.samplers[{s}] has {len(values)} values for {len(times)} keys ({interp})"
            )
        gltf.item("nodes", node, f"{where}.channels[{c}]")
        channels[(node, path)] = Sampler(times.astype(np.float64), values, interp)
    if not channels:
        return None
    start = min(float(s.times[0]) for s in channels.values())
    end = max(float(s.times[-1]) for s in channels.values())
    return Clip(names[index], channels, start, end)


class NodePoses:
    """Every node's local and world matrix at a time (the clip over the nodes' TRS).

    World matrices are remembered for the last time asked (a time step poses
    many meshes at one t)."""

    def __init__(self, gltf: GltfFile, clip: Clip | None, fallbacks: Fallbacks):
        self.nodes = gltf.items("nodes")
        self.clip = clip
        self.parent: dict[int, int] = {}
        for i, node in enumerate(self.nodes):
            for child in node.get("children", []):
                gltf.item("nodes", child, f"nodes[{i}].children")
                if child in self.parent or child == i:
                    raise gltf.error(f"nodes[{child}] has two parents (the scene is not a tree)")
                self.parent[child] = i
        driven = {node for node, path in (clip.channels if clip else {}) if path in TRS_PATHS}
        for node in sorted(driven):
            if "matrix" in self.nodes[node]:
                name = self.nodes[node].get("name") or f"nodes[{node}]"
                fallbacks.add("node animated but given by a matrix: its channels ignored", name)
        self._driven = {n for n in driven if "matrix" not in self.nodes[n]}
        self._cache: tuple[float | None, dict[int, np.ndarray]] = (None, {})

    def moves(self, node: int) -> bool:
        """Whether the node or one of its ancestors has TRS channels."""
        while True:
            if node in self._driven:
                return True
            if node not in self.parent:
                return False
            node = self.parent[node]

    def local(self, node: int, t: float | None) -> np.ndarray:
        n = self.nodes[node]
        if "matrix" in n:
            return np.asarray(n["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
        trs = [
            np.asarray(n.get("translation", (0.0, 0.0, 0.0)), dtype=np.float64),
            np.asarray(n.get("rotation", (0.0, 0.0, 0.0, 1.0)), dtype=np.float64),
            np.asarray(n.get("scale", (1.0, 1.0, 1.0)), dtype=np.float64),
        ]
        if t is not None and node in self._driven:
            for i, path in enumerate(TRS_PATHS):
                sampler = self.clip.channels.get((node, path))
                if sampler is not None:
                    trs[i] = sampler.at(t, rotation=path == "rotation")
        return trs_matrix(*trs)

    def world(self, node: int, t: float | None) -> np.ndarray:
        """The node's object-to-world matrix at ``t`` (None: the nodes' own TRS)."""
        when, cache = self._cache
        if when != t:
            cache = {}
            self._cache = (t, cache)
        if node not in cache:
            m = self.local(node, t)
            if node in self.parent:
                m = self.world(self.parent[node], t) @ m
            cache[node] = m
        return cache[node]

    def weights(self, node: int, mesh: dict, t: float | None, count: int) -> np.ndarray:
        """Morph weights of a node's mesh at ``t``: the channel's, else the node's,
        else the mesh's, else zeros."""
        sampler = self.clip.channels.get((node, "weights")) if self.clip else None
        if sampler is not None and t is not None:
            w = sampler.at(t)
        else:
            w = self.nodes[node].get("weights", mesh.get("weights", np.zeros(count)))
        w = np.asarray(w, dtype=np.float64).ravel()
        return np.pad(w, (0, max(count - len(w), 0)))[:count]

    def has_weight_channel(self, node: int) -> bool:
        return bool(self.clip) and (node, "weights") in self.clip.channels


def morphed(base: np.ndarray, targets: list[np.ndarray], weights: np.ndarray) -> np.ndarray:
    """p = p_base + sum_i w_i d_i."""
    p = base.astype(np.float64)
    for w, d in zip(weights, targets, strict=True):
        if w != 0.0:
            p = p + w * d
    return p


@dataclass
class Skin:
    """A skin's joints (nodes) and inverse bind matrices; the vertices' joints and weights."""

    joints: list[int]
    inverse_bind: np.ndarray  # (J, 4, 4)
    vertex_joints: np.ndarray  # (N, K) joint indices into ``joints``
    vertex_weights: np.ndarray  # (N, K)


def skinned(skin: Skin, poses: NodePoses, positions: np.ndarray, t: float | None) -> np.ndarray:
    """World-space positions of skinned vertices: sum_j w_j (W_j(t) IBM_j) p."""
    joint_m = np.stack([poses.world(j, t) for j in skin.joints]) @ skin.inverse_bind  # (J,4,4)
    w = skin.vertex_weights / np.maximum(skin.vertex_weights.sum(axis=1, keepdims=True), 1e-12)
    m = np.einsum("nk,nkij->nij", w, joint_m[skin.vertex_joints])  # (N, 4, 4)
    return np.einsum("nij,nj->ni", m[:, :3, :3], positions) + m[:, :3, 3]


def read_skin(gltf: GltfFile, index: int, attributes: dict, count: int, where: str) -> Skin:
    """Skin ``index`` with a primitive's JOINTS_n / WEIGHTS_n (every set)."""
    skin = gltf.item("skins", index, where)
    joints = list(skin.get("joints", []))
    for j in joints:
        gltf.item("nodes", j, f"skins[{index}].joints")
    if "inverseBindMatrices" in skin:
        ibm = gltf.accessor(skin["inverseBindMatrices"], f"skins[{index}].inverseBindMatrices")
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1).astype(np.float64)  # column-major
    else:
        ibm = np.tile(np.eye(4), (len(joints), 1, 1))
    if len(ibm) != len(joints):
        raise gltf.error(
            f"skins[{index}] has {len(ibm)} inverse bind matrices for {len(joints)} joints"
        )
    sets = []
    n = 0
    while f"JOINTS_{n}" in attributes and f"WEIGHTS_{n}" in attributes:
        j = gltf.accessor(attributes[f"JOINTS_{n}"], f"{where} JOINTS_{n}").astype(np.int64)
        w = gltf.accessor(attributes[f"WEIGHTS_{n}"], f"{where} WEIGHTS_{n}").astype(np.float64)
        if len(j) != count or len(w) != count:
            raise gltf.error(f"{where}: JOINTS_{n}/WEIGHTS_{n} do not have one entry per vertex")
        sets.append((j, w))
        n += 1
    if not sets:
        raise gltf.error(f"{where} is skinned but has no JOINTS_0 and WEIGHTS_0")
    vj = np.concatenate([j for j, _ in sets], axis=1)
    vw = np.concatenate([w for _, w in sets], axis=1)
    if vj.min() < 0 or vj.max() >= len(joints):
        raise gltf.error(f"{where}: JOINTS_n refer to joints the skin does not have")
    return Skin(joints, ibm, vj, vw)
