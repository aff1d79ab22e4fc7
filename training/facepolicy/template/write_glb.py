"""Write a HeadAsset as a plain glTF binary: float32 attributes, no compression or quantization,
identity node transforms, so that any glTF loader (three.js GLTFLoader included) reads it and
Python reads it back without decoders."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pygltflib

from .arkit import ARKIT_NAMES
from .extract import HeadAsset

ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963


class _Builder:
    def __init__(self):
        self.blob = bytearray()
        self.views: list[pygltflib.BufferView] = []
        self.accessors: list[pygltflib.Accessor] = []

    def _view(self, data: bytes, target: int | None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        self.views.append(pygltflib.BufferView(buffer=0, byteOffset=len(self.blob), byteLength=len(data), target=target))
        self.blob.extend(data)
        return len(self.views) - 1

    def raw_view(self, data: bytes) -> int:
        return self._view(data, None)

    def add(self, array: np.ndarray, kind: str, target: int | None = ARRAY_BUFFER, minmax: bool = False) -> int:
        array = np.ascontiguousarray(array)
        ctype = {np.dtype(np.float32): pygltflib.FLOAT, np.dtype(np.uint32): pygltflib.UNSIGNED_INT,
                 np.dtype(np.uint16): pygltflib.UNSIGNED_SHORT}[array.dtype]
        view = self._view(array.tobytes(), target)
        flat = array.reshape(len(array), -1)
        acc = pygltflib.Accessor(bufferView=view, componentType=ctype, count=len(array), type=kind)
        if minmax:
            acc.min = [float(v) for v in flat.min(0)]
            acc.max = [float(v) for v in flat.max(0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def write_template_glb(asset: HeadAsset, path: str | Path) -> None:
    path = Path(path)
    b = _Builder()
    g = pygltflib.GLTF2(asset=pygltflib.Asset(version="2.0", generator="facepolicy template"))
    g.scene = 0
    material = None
    if asset.material or asset.texture:
        mat = pygltflib.Material(
            name=asset.material.get("name", "face"),
            doubleSided=asset.material.get("doubleSided", False),
            pbrMetallicRoughness=pygltflib.PbrMetallicRoughness(
                baseColorFactor=asset.material.get("baseColorFactor", [1, 1, 1, 1]), metallicFactor=0.0, roughnessFactor=1.0))
        if asset.texture is not None:
            data, mime = asset.texture
            g.images = [pygltflib.Image(bufferView=b.raw_view(data), mimeType=mime)]
            g.samplers = [pygltflib.Sampler(magFilter=9729, minFilter=9987)]
            if mime == "image/ktx2":
                # KTX2 images are only reachable through KHR_texture_basisu (KTX2Loader in three.js).
                g.textures = [pygltflib.Texture(sampler=0, extensions={"KHR_texture_basisu": {"source": 0}})]
                g.extensionsUsed = ["KHR_texture_basisu"]
                g.extensionsRequired = ["KHR_texture_basisu"]
            else:
                g.textures = [pygltflib.Texture(sampler=0, source=0)]
            mat.pbrMetallicRoughness.baseColorTexture = pygltflib.TextureInfo(index=0)
        g.materials = [mat]
        material = 0

    for name, part in asset.parts.items():
        attrs = pygltflib.Attributes(POSITION=b.add(part.positions.astype(np.float32), "VEC3", minmax=True))
        if part.normals is not None:
            attrs.NORMAL = b.add(part.normals.astype(np.float32), "VEC3")
        if part.uvs is not None:
            attrs.TEXCOORD_0 = b.add(part.uvs.astype(np.float32), "VEC2")
        idx_dtype = np.uint16 if len(part.positions) < 65535 else np.uint32
        indices = b.add(part.faces.reshape(-1).astype(idx_dtype), "SCALAR", target=ELEMENT_ARRAY_BUFFER)
        prim = pygltflib.Primitive(attributes=attrs, indices=indices, material=material, mode=pygltflib.TRIANGLES)
        mesh = pygltflib.Mesh(name=name, primitives=[prim])
        if name == "head":
            prim.targets = [{"POSITION": b.add(d.astype(np.float32), "VEC3", minmax=True)} for d in asset.morph_deltas]
            mesh.weights = [0.0] * len(ARKIT_NAMES)
            mesh.extras = {"targetNames": list(ARKIT_NAMES)}
        g.meshes.append(mesh)
        g.nodes.append(pygltflib.Node(name=name, mesh=len(g.meshes) - 1))
    g.scenes = [pygltflib.Scene(name="template", nodes=list(range(len(g.nodes))))]

    if asset.capture_times is not None:
        t = b.add(asset.capture_times.astype(np.float32), "SCALAR", target=None, minmax=True)
        w = b.add(asset.capture_weights.reshape(-1).astype(np.float32), "SCALAR", target=None)
        g.animations = [pygltflib.Animation(
            name="capture",
            samplers=[pygltflib.AnimationSampler(input=t, output=w, interpolation="LINEAR")],
            channels=[pygltflib.AnimationChannel(sampler=0, target=pygltflib.AnimationChannelTarget(node=0, path="weights"))])]

    g.bufferViews, g.accessors = b.views, b.accessors
    g.buffers = [pygltflib.Buffer(byteLength=len(b.blob))]
    g.set_binary_blob(bytes(b.blob))
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    g.save_binary(str(tmp))
    os.replace(tmp, path)
