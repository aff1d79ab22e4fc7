"""Reading glTF binaries into numpy: accessors (with KHR_mesh_quantization's integer types),
EXT_meshopt_compression buffer views, node world transforms."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pygltflib

COMPONENT_DTYPES = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
TYPE_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
# Extensions this reader resolves itself; anything else that is *required* cannot be read.
SUPPORTED_REQUIRED = {"KHR_mesh_quantization", "EXT_meshopt_compression", "KHR_texture_basisu", "KHR_texture_transform"}


class GltfError(ValueError):
    """The file is not a glTF head we can read; the message names the file."""


class GltfReader:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise GltfError(f"{self.path}: no such file")
        try:
            self.gltf = pygltflib.GLTF2().load(str(self.path))
        except Exception as exc:  # pygltflib raises assorted errors on junk input
            raise GltfError(f"{self.path}: not a readable glTF/GLB file ({type(exc).__name__}: {exc})") from exc
        if self.gltf is None or not self.gltf.meshes:
            raise GltfError(f"{self.path}: glTF file contains no meshes")
        unsupported = set(self.gltf.extensionsRequired or []) - SUPPORTED_REQUIRED
        if unsupported:
            raise GltfError(f"{self.path}: requires unsupported glTF extensions {sorted(unsupported)} "
                            "(re-export it without them, e.g. without Draco)")
        self._views: dict[int, bytes] = {}

    def buffer_bytes(self, index: int) -> bytes:
        buf = self.gltf.buffers[index]
        if buf.uri is None:
            data = self.gltf.binary_blob()
            if data is None:
                raise GltfError(f"{self.path}: buffer {index} has no data (missing GLB BIN chunk)")
            return data
        if buf.uri.startswith("data:"):
            return self.gltf.decode_data_uri(buf.uri)
        external = self.path.parent / buf.uri
        if not external.is_file():
            raise GltfError(f"{self.path}: external buffer {buf.uri!r} not found next to the file")
        return external.read_bytes()

    def view_bytes(self, index: int) -> bytes:
        """A buffer view's bytes, decompressing EXT_meshopt_compression views."""
        if index in self._views:
            return self._views[index]
        view = self.gltf.bufferViews[index]
        meshopt = (view.extensions or {}).get("EXT_meshopt_compression")
        if meshopt is None:
            data = self.buffer_bytes(view.buffer)
            start = view.byteOffset or 0
            out = data[start:start + view.byteLength]
            if len(out) != view.byteLength:
                raise GltfError(f"{self.path}: buffer view {index} runs past the end of its buffer")
        else:
            out = self._decode_meshopt(index, meshopt)
        self._views[index] = out
        return out

    def _decode_meshopt(self, index: int, ext: dict) -> bytes:
        import meshoptimizer

        data = self.buffer_bytes(ext["buffer"])
        start = ext.get("byteOffset", 0)
        src = np.frombuffer(data[start:start + ext["byteLength"]], dtype=np.uint8)
        count, stride, mode = ext["count"], ext["byteStride"], ext["mode"]
        try:
            if mode == "ATTRIBUTES":
                # (the wrapper's dtype= path under-allocates its output; the default path is sound)
                decoded = np.ascontiguousarray(meshoptimizer.decode_vertex_buffer(count, stride, src.tobytes())).view(np.uint8).reshape(-1)
                filt = ext.get("filter", "NONE")
                if filt == "OCTAHEDRAL":
                    decoded = meshoptimizer.decode_filter_oct(decoded, count, stride)
                elif filt == "QUATERNION":
                    decoded = meshoptimizer.decode_filter_quat(decoded, count, stride)
                elif filt == "EXPONENTIAL":
                    decoded = meshoptimizer.decode_filter_exp(decoded, count, stride)
                elif filt != "NONE":
                    raise GltfError(f"{self.path}: buffer view {index}: unknown meshopt filter {filt!r}")
            elif mode == "TRIANGLES":
                decoded = meshoptimizer.decode_index_buffer(count, stride, src.tobytes())
            elif mode == "INDICES":
                decoded = meshoptimizer.decode_index_sequence(count, stride, src.tobytes())
            else:
                raise GltfError(f"{self.path}: buffer view {index}: unknown meshopt mode {mode!r}")
        except (RuntimeError, ValueError) as exc:
            if isinstance(exc, GltfError):
                raise
            raise GltfError(f"{self.path}: buffer view {index}: meshopt decoding failed ({exc})") from exc
        # The index decoders write `stride`-byte indices into a uint32 array: keep the bytes written.
        raw = np.ascontiguousarray(decoded).tobytes()[: count * stride]
        if len(raw) != count * stride:
            raise GltfError(f"{self.path}: buffer view {index}: decoded {len(raw)} bytes, expected {count * stride}")
        return raw

    def accessor(self, index: int, dequantize: bool = True) -> np.ndarray:
        """Accessor data as (count, width) or (count,); normalized integers become floats in [-1, 1]
        or [0, 1] as the spec defines, unnormalized integers stay integers unless dequantize."""
        acc = self.gltf.accessors[index]
        dtype = np.dtype(COMPONENT_DTYPES[acc.componentType])
        width = TYPE_WIDTHS[acc.type]
        if acc.bufferView is None:
            out = np.zeros((acc.count, width), dtype)
        else:
            view = self.gltf.bufferViews[acc.bufferView]
            data = self.view_bytes(acc.bufferView)
            elem = dtype.itemsize * width
            stride = view.byteStride or elem
            offset = acc.byteOffset or 0
            need = offset + stride * (acc.count - 1) + elem
            if acc.count and need > len(data):
                raise GltfError(f"{self.path}: accessor {index} runs past the end of buffer view {acc.bufferView}")
            out = np.ndarray((acc.count, width), dtype=dtype, buffer=data, offset=offset, strides=(stride, dtype.itemsize)).copy()
        if acc.sparse is not None:
            sp = acc.sparse
            idx_dtype = COMPONENT_DTYPES[sp.indices.componentType]
            idx = np.frombuffer(self.view_bytes(sp.indices.bufferView), idx_dtype, sp.count, sp.indices.byteOffset or 0)
            vals = np.frombuffer(self.view_bytes(sp.values.bufferView), dtype, sp.count * width, sp.values.byteOffset or 0)
            out[idx.astype(np.int64)] = vals.reshape(sp.count, width)
        if acc.normalized:
            if dtype.kind == "i":
                out = np.maximum(out.astype(np.float64) / np.iinfo(dtype).max, -1.0)
            elif dtype.kind == "u":
                out = out.astype(np.float64) / np.iinfo(dtype).max
        elif dequantize:
            out = out.astype(np.float64)
        return out[:, 0] if width == 1 else out

    def node_world_matrices(self) -> list[np.ndarray]:
        """4x4 world matrix of every node (identity for nodes outside the scene graph)."""
        nodes = self.gltf.nodes
        world = [np.eye(4) for _ in nodes]
        parent = {c: i for i, n in enumerate(nodes) for c in (n.children or [])}

        def local(n: pygltflib.Node) -> np.ndarray:
            if n.matrix:
                return np.array(n.matrix, dtype=np.float64).reshape(4, 4).T  # glTF is column-major
            t = np.array(n.translation or [0, 0, 0], dtype=np.float64)
            x, y, z, w = n.rotation or [0, 0, 0, 1]
            r = np.array([
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ])
            s = np.array(n.scale or [1, 1, 1], dtype=np.float64)
            m = np.eye(4)
            m[:3, :3] = r * s[None, :]
            m[:3, 3] = t
            return m

        done: dict[int, np.ndarray] = {}

        def resolve(i: int, depth: int = 0) -> np.ndarray:
            if i in done:
                return done[i]
            if depth > len(nodes):
                raise GltfError(f"{self.path}: node hierarchy has a cycle")
            m = local(nodes[i])
            if i in parent:
                m = resolve(parent[i], depth + 1) @ m
            done[i] = m
            return m

        for i in range(len(nodes)):
            world[i] = resolve(i)
        return world

    def node_path_names(self) -> list[str]:
        """Each node's name joined with its ancestors' ('Empty/grp_scale/.../head/'), for finding
        meshes by the name of an enclosing group when the mesh node itself is unnamed."""
        nodes = self.gltf.nodes
        parent = {c: i for i, n in enumerate(nodes) for c in (n.children or [])}
        out = []
        for i in range(len(nodes)):
            names, j, guard = [], i, 0
            while j is not None and guard <= len(nodes):
                names.append(nodes[j].name or "")
                j, guard = parent.get(j), guard + 1
            out.append("/".join(reversed(names)))
        return out
