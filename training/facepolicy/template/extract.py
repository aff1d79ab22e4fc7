"""Turn any glTF head with ARKit-named morph targets into the project's template: node transforms
baked into the vertices, metres, +Y up, face toward +Z, origin at the head's centre, morph targets
in ARKit order."""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .arkit import ARKIT_INDEX, ARKIT_NAMES, REQUIRED_FOR_SPEECH, canonical_name
from .gltf import GltfError, GltfReader

# Optional meshes that travel with the head, found by their node's (or an enclosing group's) name.
PART_PATTERNS = {
    "eyeLeft": re.compile(r"(eye_?l(eft)?$|left_?eye)", re.I),
    "eyeRight": re.compile(r"(eye_?r(ight)?$|right_?eye)", re.I),
    "teeth": re.compile(r"(teeth|tooth)", re.I),
}


@dataclass
class MeshPart:
    positions: np.ndarray  # float32 (V, 3)
    normals: np.ndarray | None  # float32 (V, 3)
    uvs: np.ndarray | None  # float32 (V, 2), texture transform already applied
    faces: np.ndarray  # int32 (F, 3)


@dataclass
class HeadAsset:
    source: Path
    parts: dict[str, MeshPart]  # 'head' first, then eyeLeft / eyeRight / teeth where present
    morph_deltas: np.ndarray  # float32 (52, V, 3), ARKit order, zeros for missing targets
    missing_targets: list[str]
    capture_times: np.ndarray | None = None  # (T,) seconds: the head's own weight animation
    capture_weights: np.ndarray | None = None  # (T, 52)
    texture: tuple[bytes, str] | None = None  # (image bytes, mime type), carried over untouched
    material: dict = field(default_factory=dict)  # baseColorFactor, doubleSided, ...


def _target_names(reader: GltfReader, mesh) -> list[str]:
    names = (mesh.extras or {}).get("targetNames")
    if not names and mesh.primitives:
        names = (mesh.primitives[0].extras or {}).get("targetNames")
    return list(names or [])


def _find_head(reader: GltfReader) -> tuple[int, list[str]]:
    best, best_names, best_hits = -1, [], 0
    for i, mesh in enumerate(reader.gltf.meshes):
        names = _target_names(reader, mesh)
        n_targets = len(mesh.primitives[0].targets or []) if mesh.primitives else 0
        if names and len(names) != n_targets:
            raise GltfError(f"{reader.path}: mesh {i} lists {len(names)} targetNames but has {n_targets} morph targets")
        hits = sum(canonical_name(n) is not None for n in names)
        if hits > best_hits:
            best, best_names, best_hits = i, names, hits
    if best < 0:
        raise GltfError(
            f"{reader.path}: no mesh has ARKit-named morph targets (expected names such as jawOpen, "
            "mouthClose, eyeBlink_L in mesh.extras.targetNames); export the head with its blendshape names")
    found = {canonical_name(n) for n in best_names}
    lacking = [n for n in REQUIRED_FOR_SPEECH if n not in found]
    if lacking:
        raise GltfError(f"{reader.path}: the head's morph targets lack {lacking}, which speech animation needs")
    return best, best_names


def _texture_transform(reader: GltfReader, prim) -> tuple[np.ndarray, np.ndarray, float]:
    offset, scale, rotation = np.zeros(2), np.ones(2), 0.0
    if prim.material is not None:
        pbr = reader.gltf.materials[prim.material].pbrMetallicRoughness
        tex = pbr.baseColorTexture if pbr else None
        tt = ((tex.extensions or {}).get("KHR_texture_transform") if tex else None) or {}
        offset = np.array(tt.get("offset", [0, 0]), dtype=np.float64)
        scale = np.array(tt.get("scale", [1, 1]), dtype=np.float64)
        rotation = float(tt.get("rotation", 0.0))
    return offset, scale, rotation


def _read_part(reader: GltfReader, mesh_index: int, world: np.ndarray, with_targets: bool):
    mesh = reader.gltf.meshes[mesh_index]
    lin = world[:3, :3]
    normal_m = np.linalg.inv(lin).T
    flip = np.linalg.det(lin) < 0  # a mirroring transform reverses triangle winding
    pos, nrm, uvs, faces, targets = [], [], [], [], []
    base = 0
    for p_i, prim in enumerate(mesh.primitives):
        if prim.mode not in (None, 4):
            raise GltfError(f"{reader.path}: mesh {mesh_index} primitive {p_i} is not a triangle list (mode {prim.mode})")
        a = prim.attributes
        if a.POSITION is None:
            raise GltfError(f"{reader.path}: mesh {mesh_index} primitive {p_i} has no POSITION")
        p = reader.accessor(a.POSITION)
        n = len(p)
        pos.append(p @ lin.T + world[:3, 3])
        if a.NORMAL is not None:
            nn = reader.accessor(a.NORMAL) @ normal_m.T
            nrm.append(nn / np.maximum(np.linalg.norm(nn, axis=1, keepdims=True), 1e-12))
        if a.TEXCOORD_0 is not None:
            uv = reader.accessor(a.TEXCOORD_0)
            offset, scale, rot = _texture_transform(reader, prim)
            c, s = np.cos(rot), np.sin(rot)
            # KHR_texture_transform: uv' = T * R * S * uv, with the spec's rotation sign.
            uv = uv * scale
            uv = np.stack([c * uv[:, 0] + s * uv[:, 1], -s * uv[:, 0] + c * uv[:, 1]], axis=1) + offset
            uvs.append(uv)
        idx = reader.accessor(prim.indices, dequantize=False).astype(np.int64) if prim.indices is not None else np.arange(n)
        if len(idx) % 3 or (len(idx) and (idx.min() < 0 or idx.max() >= n)):
            raise GltfError(f"{reader.path}: mesh {mesh_index} primitive {p_i} has invalid triangle indices")
        tri = idx.reshape(-1, 3)
        if flip:
            tri = tri[:, ::-1]
        faces.append(tri + base)
        if with_targets:
            targets.append([reader.accessor(t["POSITION"]) @ lin.T if "POSITION" in t else np.zeros((n, 3))
                            for t in (prim.targets or [])])
        base += n
    part = MeshPart(
        positions=np.concatenate(pos).astype(np.float64),
        normals=np.concatenate(nrm).astype(np.float32) if len(nrm) == len(pos) else None,
        uvs=np.concatenate(uvs).astype(np.float32) if len(uvs) == len(pos) else None,
        faces=np.concatenate(faces).astype(np.int32),
    )
    deltas = None
    if with_targets:
        counts = {len(t) for t in targets}
        if len(counts) != 1:
            raise GltfError(f"{reader.path}: mesh {mesh_index} primitives disagree on the number of morph targets")
        deltas = np.concatenate([np.stack(t) for t in targets], axis=1) if targets[0] else np.zeros((0, base, 3))
    return part, deltas


def _metres_factor(head: np.ndarray) -> float:
    """Heads come in cm, m, or a scene's display units; pick the power of ten that makes the head
    0.08-0.8 m wide (a human head is about 0.15 m)."""
    width = float(np.ptp(head[:, 0]))
    if not np.isfinite(width) or width <= 0:
        raise ValueError("degenerate head mesh (zero width)")
    return float(10.0 ** -np.floor(np.log10(width / 0.08)))


def extract_head(path: str | Path) -> HeadAsset:
    reader = GltfReader(path)
    g = reader.gltf
    head_mesh, names = _find_head(reader)
    worlds = reader.node_world_matrices()
    paths = reader.node_path_names()
    instances = {}
    for i, node in enumerate(g.nodes):
        if node.mesh is not None:
            instances.setdefault(node.mesh, i)
    if head_mesh not in instances:
        raise GltfError(f"{reader.path}: the head mesh {head_mesh} is not placed by any node")
    head_node = instances[head_mesh]
    head, raw_deltas = _read_part(reader, head_mesh, worlds[head_node], with_targets=True)

    deltas = np.zeros((len(ARKIT_NAMES), len(head.positions), 3))
    seen = set()
    for k, name in enumerate(names):
        canon = canonical_name(name)
        if canon is not None and canon not in seen:
            deltas[ARKIT_INDEX[canon]] = raw_deltas[k]
            seen.add(canon)
    missing = [n for n in ARKIT_NAMES if n not in seen]

    parts = {"head": head}
    for mesh_i, node_i in instances.items():
        if mesh_i == head_mesh:
            continue
        segs = [s for s in paths[node_i].split("/") if s]
        for part_name, pattern in PART_PATTERNS.items():
            if part_name not in parts and any(pattern.search(s) for s in reversed(segs)):
                parts[part_name] = _read_part(reader, mesh_i, worlds[node_i], with_targets=False)[0]
                break

    # Orientation check: opening the jaw must move the chin down (-Y) and the face must look +Z.
    jaw = deltas[ARKIT_INDEX["jawOpen"]]
    moving = np.linalg.norm(jaw, axis=1) > 0.5 * np.linalg.norm(jaw, axis=1).max()
    centre = 0.5 * (head.positions.min(0) + head.positions.max(0))
    if jaw[moving, 1].mean() >= 0 or head.positions[moving, 2].mean() <= centre[2]:
        raise GltfError(f"{reader.path}: after its node transforms the head is not +Y up and facing +Z "
                        "(jawOpen should move the chin down, in front of the head's centre); "
                        "re-export it in glTF's convention")

    factor = _metres_factor(head.positions)
    for part in parts.values():
        part.positions = ((part.positions - centre) * factor).astype(np.float32)
    deltas = (deltas * factor).astype(np.float32)

    asset = HeadAsset(source=reader.path, parts=parts, morph_deltas=deltas, missing_targets=missing)

    # The head's own weights animation (Face Cap ships a 30 fps capture clip): keep it.
    for anim in g.animations or []:
        for ch in anim.channels:
            if ch.target.node == head_node and ch.target.path == "weights":
                s = anim.samplers[ch.sampler]
                times = reader.accessor(s.input).reshape(-1)
                w = reader.accessor(s.output).reshape(len(times), -1)
                if w.shape[1] != len(names):
                    raise GltfError(f"{reader.path}: weights animation has {w.shape[1]} channels for {len(names)} targets")
                out = np.zeros((len(times), len(ARKIT_NAMES)), np.float32)
                for k, name in enumerate(names):
                    canon = canonical_name(name)
                    if canon is not None:
                        out[:, ARKIT_INDEX[canon]] = w[:, k]
                asset.capture_times, asset.capture_weights = times.astype(np.float32), out
                break
        if asset.capture_times is not None:
            break

    prim = g.meshes[head_mesh].primitives[0]
    if prim.material is not None:
        mat = g.materials[prim.material]
        pbr = mat.pbrMetallicRoughness
        asset.material = {
            "name": mat.name or "face",
            "baseColorFactor": list(pbr.baseColorFactor) if pbr and pbr.baseColorFactor else [1, 1, 1, 1],
            "doubleSided": bool(mat.doubleSided),
        }
        tex = pbr.baseColorTexture if pbr else None
        if tex is not None:
            texture = g.textures[tex.index]
            src = texture.source
            if src is None:
                src = (texture.extensions or {}).get("KHR_texture_basisu", {}).get("source")
            if src is not None:
                image = g.images[src]
                if image.bufferView is not None:
                    asset.texture = (reader.view_bytes(image.bufferView), image.mimeType or "image/png")
                elif image.uri and not image.uri.startswith("data:"):
                    f = reader.path.parent / image.uri
                    if f.is_file():
                        mime = "image/ktx2" if f.suffix == ".ktx2" else ("image/jpeg" if f.suffix in (".jpg", ".jpeg") else "image/png")
                        asset.texture = (f.read_bytes(), mime)
    return asset
