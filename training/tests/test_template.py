"""Template extraction: the shipped Face Cap head, a small head built here (plain and
meshopt-compressed), and the errors for heads we cannot use."""
from __future__ import annotations

import json

import numpy as np
import pygltflib
import pytest
from facepolicy.template import build_template, default_glb, load_template
from facepolicy.template.arkit import ARKIT_INDEX, ARKIT_NAMES
from facepolicy.template.gltf import GltfError

# Apple's spelling, not the project's: the extractor must map it.
APPLE_NAMES = ["jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "eyeBlinkLeft", "eyeBlinkRight", "browInnerUp",
               "mouthSmileLeft", "notAnArkitShape"]


def _head_geometry():
    """An ellipsoid 'head' in centimetres, looking toward +Z, with simple ARKit-like targets."""
    n_lat, n_lon = 14, 20
    pts = []
    for i in range(n_lat + 1):
        th = np.pi * i / n_lat
        for j in range(n_lon):
            ph = 2 * np.pi * j / n_lon
            pts.append([8 * np.sin(th) * np.sin(ph), 11 * np.cos(th), 9 * np.sin(th) * np.cos(ph)])
    p = np.array(pts, np.float32)
    faces = []
    for i in range(n_lat):
        for j in range(n_lon):
            a, b = i * n_lon + j, i * n_lon + (j + 1) % n_lon
            c, d = a + n_lon, b + n_lon
            faces += [[a, c, b], [b, c, d]]
    faces = np.array(faces, np.uint16)
    front = p[:, 2] > 4
    mouth = front & (np.abs(p[:, 1] + 4) < 2.5) & (np.abs(p[:, 0]) < 4)
    chin = front & (p[:, 1] < -3)
    eye_l = front & (np.abs(p[:, 1] - 2) < 1.5) & (p[:, 0] > 1) & (p[:, 0] < 5)
    eye_r = front & (np.abs(p[:, 1] - 2) < 1.5) & (p[:, 0] < -1) & (p[:, 0] > -5)
    d = {}
    d["jawOpen"] = np.where(chin[:, None], [0, -3.0, -1.0], 0)
    d["mouthClose"] = np.where(mouth[:, None] & (p[:, 1:2] < -4), [0, 2.0, 0], 0)
    d["mouthFunnel"] = np.where(mouth[:, None], [0, 0, 1.0], 0)
    d["mouthPucker"] = np.where(mouth[:, None], [0, 0, 1.5], 0) * (1 - np.abs(p[:, 1:2] + 4) / 2.5)
    d["eyeBlinkLeft"] = np.where(eye_l[:, None], [0, -0.8, 0], 0)
    d["eyeBlinkRight"] = np.where(eye_r[:, None], [0, -0.8, 0], 0)
    d["browInnerUp"] = np.where((front & (p[:, 1] > 4))[:, None], [0, 0.7, 0], 0)
    d["mouthSmileLeft"] = np.where((mouth & (p[:, 0] > 1))[:, None], [0.5, 0.5, 0], 0)
    d["notAnArkitShape"] = np.ones_like(p)
    return p, faces, {k: v.astype(np.float32) for k, v in d.items()}


def make_head_glb(path, names=APPLE_NAMES, compress=False, eye_mesh=True):
    import meshoptimizer

    p, faces, deltas = _head_geometry()
    blob = bytearray()
    views, accessors = [], []
    fallback_len = 0

    def add(arr, kind, ctype, target=None, minmax=False, count=None):
        nonlocal fallback_len
        arr = np.ascontiguousarray(arr)
        while len(blob) % 4:
            blob.append(0)
        if compress and kind != "SCALAR":
            stride = arr.itemsize * arr.shape[1]
            enc = meshoptimizer.encode_vertex_buffer(arr.astype(np.float32), len(arr), stride)
            ext = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(enc), "byteStride": stride,
                   "mode": "ATTRIBUTES", "count": len(arr)}
            blob.extend(enc)
            views.append(pygltflib.BufferView(buffer=1, byteOffset=fallback_len, byteLength=arr.nbytes,
                                              byteStride=stride, extensions={"EXT_meshopt_compression": ext}))
            fallback_len += arr.nbytes
        elif compress:
            enc = meshoptimizer.encode_index_buffer(arr.astype(np.uint32), len(arr), int(arr.max()) + 1)
            ext = {"buffer": 0, "byteOffset": len(blob), "byteLength": len(enc), "byteStride": 4,
                   "mode": "TRIANGLES", "count": len(arr)}
            blob.extend(enc)
            views.append(pygltflib.BufferView(buffer=1, byteOffset=fallback_len, byteLength=len(arr) * 4,
                                              extensions={"EXT_meshopt_compression": ext}))
            fallback_len += len(arr) * 4
            ctype = pygltflib.UNSIGNED_INT
        else:
            views.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=arr.nbytes, target=target))
            blob.extend(arr.tobytes())
        acc = pygltflib.Accessor(bufferView=len(views) - 1, componentType=ctype, count=count or len(arr), type=kind)
        if minmax:
            acc.min, acc.max = arr.min(0).tolist(), arr.max(0).tolist()
        accessors.append(acc)
        return len(accessors) - 1

    F = pygltflib.FLOAT
    pos = add(p, "VEC3", F, minmax=True)
    idx = add(faces.reshape(-1), "SCALAR", pygltflib.UNSIGNED_SHORT)
    targets = [{"POSITION": add(deltas[n], "VEC3", F, minmax=True)} for n in names if n in deltas]
    head = pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=pos), indices=idx,
                                                          targets=targets)],
                          extras={"targetNames": [n for n in names if n in deltas]})
    meshes = [head]
    nodes = [pygltflib.Node(name="root", children=[1] + ([2] if eye_mesh else []), scale=[0.01, 0.01, 0.01]),
             pygltflib.Node(name="head", mesh=0)]
    if eye_mesh:
        eye = (p[:42] * 0.1 + [3, 2, 8]).astype(np.float32)
        ep = add(eye, "VEC3", F, minmax=True)
        meshes.append(pygltflib.Mesh(primitives=[pygltflib.Primitive(attributes=pygltflib.Attributes(POSITION=ep))]))
        nodes.append(pygltflib.Node(name="grp_eyeLeft", mesh=1))
    g = pygltflib.GLTF2(scene=0, scenes=[pygltflib.Scene(nodes=[0])], nodes=nodes, meshes=meshes,
                        accessors=accessors, bufferViews=views)
    g.buffers = [pygltflib.Buffer(byteLength=len(blob))]
    if compress:
        g.buffers.append(pygltflib.Buffer(byteLength=fallback_len, extensions={"EXT_meshopt_compression": {"fallback": True}}))
        g.extensionsUsed = g.extensionsRequired = ["EXT_meshopt_compression"]
    g.set_binary_blob(bytes(blob))
    g.save_binary(str(path))
    return p, faces, deltas


@pytest.fixture(scope="module")
def facecap(tmp_path_factory):
    return build_template(default_glb(), tmp_path_factory.mktemp("facecap"))


def test_facecap_head_is_decoded_whole(facecap):
    t = facecap
    assert t.neutral.shape == (2694, 3) and t.faces.shape == (5032, 3)
    assert t.morph_names == ARKIT_NAMES and t.morph_deltas.shape == (52, 2694, 3)
    assert t.faces.min() == 0 and t.faces.max() == 2693
    # Every triangle is a real triangle (the index codec decoded correctly).
    tri = t.neutral[t.faces]
    area = np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    assert (area > 0).mean() > 0.99
    # Metres, centred, a human-sized head: 10-30 cm wide.
    width = np.ptp(t.neutral[:, 0])
    assert 0.1 < width < 0.3
    assert np.abs(t.neutral.mean(0)).max() < 0.05
    assert np.linalg.norm(t.morph_deltas[ARKIT_INDEX["tongueOut"]]) == 0  # empty in the source, as documented
    assert t.capture_weights.shape == (335, 52) and t.capture_fps == pytest.approx(30, abs=0.1)


def test_facecap_orientation_y_up_facing_z(facecap):
    t = facecap
    jaw = t.morph_deltas[ARKIT_INDEX["jawOpen"]]
    moving = np.linalg.norm(jaw, axis=1) > 0.01
    assert jaw[moving, 1].mean() < -0.01  # the chin goes down
    blink = np.linalg.norm(t.morph_deltas[ARKIT_INDEX["eyeBlink_L"]], axis=1) > 1e-3
    assert t.neutral[blink, 1].mean() > t.neutral[t.lip, 1].mean()  # eyes above lips
    assert t.neutral[t.lip, 2].mean() > 0.05  # lips at the front (+Z)


def test_template_glb_is_plain_gltf_with_named_meshes(facecap):
    g = pygltflib.GLTF2().load(str(facecap.path / "template.glb"))
    assert set(g.extensionsRequired or []) <= {"KHR_texture_basisu"}
    assert "EXT_meshopt_compression" not in (g.extensionsUsed or [])
    assert {m.name for m in g.meshes} == {"head", "eyeLeft", "eyeRight", "teeth"}
    for node in g.nodes:
        assert not node.matrix and not node.translation and not node.rotation and not node.scale
    head = next(m for m in g.meshes if m.name == "head")
    assert head.extras["targetNames"] == ARKIT_NAMES
    prim = head.primitives[0]
    assert prim.attributes.TEXCOORD_0 is not None and prim.attributes.NORMAL is not None
    for acc_i in [prim.attributes.POSITION] + [t["POSITION"] for t in prim.targets]:
        assert g.accessors[acc_i].componentType == pygltflib.FLOAT and g.accessors[acc_i].min is not None
    assert g.images[0].mimeType == "image/ktx2"
    assert (facecap.path / "NOTICE").read_text().count("Face Cap") >= 1


def test_regions_are_on_the_lips_and_upper_face(facecap):
    t = facecap
    regions = json.loads((t.path / "regions.json").read_text())
    assert regions["head_vertex_count"] == 2694 and regions["method"]
    assert 100 < len(t.lip) < 500 and 200 < len(t.upper_face) < 1500
    assert not set(t.lip.tolist()) & set(t.upper_face.tolist())
    lip_y, up_y = t.neutral[t.lip, 1], t.neutral[t.upper_face, 1]
    assert lip_y.max() < up_y.min()
    jaw = np.linalg.norm(t.morph_deltas[ARKIT_INDEX["jawOpen"]], axis=1)
    assert jaw[t.upper_face].max() < 1e-3 < jaw[t.lip].mean()
    assert (t.path / "regions.png").stat().st_size > 10_000


def test_vertices_are_template_plus_weighted_deltas(facecap):
    t = facecap
    w = np.zeros((3, 52), np.float32)
    w[1, ARKIT_INDEX["jawOpen"]] = 1.0
    w[2, ARKIT_INDEX["jawOpen"]] = 0.5
    w[2, ARKIT_INDEX["mouthSmile_L"]] = 0.25
    v = t.vertices(w)
    np.testing.assert_array_equal(v[0], t.neutral)
    np.testing.assert_allclose(v[1], t.neutral + t.morph_deltas[ARKIT_INDEX["jawOpen"]], atol=1e-6)
    expect = t.neutral + 0.5 * t.morph_deltas[ARKIT_INDEX["jawOpen"]] + 0.25 * t.morph_deltas[ARKIT_INDEX["mouthSmile_L"]]
    np.testing.assert_allclose(v[2], expect, atol=1e-6)


@pytest.mark.parametrize("compress", [False, True], ids=["plain", "meshopt"])
def test_any_arkit_head_goes_through_the_same_code(tmp_path, compress):
    src = tmp_path / "head.glb"
    p, faces, deltas = make_head_glb(src, compress=compress)
    t = build_template(src, tmp_path / "out")
    assert t.neutral.shape == p.shape and len(t.faces) == len(faces)
    # Centimetres under a 0.01 node scale -> metres; centred on the head.
    np.testing.assert_allclose(t.neutral, (p - 0.5 * (p.min(0) + p.max(0))) * 0.01, atol=1e-6)
    np.testing.assert_array_equal(np.sort(t.faces, axis=1), np.sort(faces.astype(np.int32), axis=1))
    # Apple names mapped to the project's, missing ARKit shapes are zero, foreign shapes dropped.
    np.testing.assert_allclose(t.morph_deltas[ARKIT_INDEX["eyeBlink_L"]], deltas["eyeBlinkLeft"] * 0.01, atol=1e-7)
    np.testing.assert_allclose(t.morph_deltas[ARKIT_INDEX["mouthSmile_L"]], deltas["mouthSmileLeft"] * 0.01, atol=1e-7)
    assert np.all(t.morph_deltas[ARKIT_INDEX["cheekPuff"]] == 0)
    regions = json.loads((tmp_path / "out" / "regions.json").read_text())
    assert "cheekPuff" in regions["missing_targets"] and len(t.lip) > 0 and len(t.upper_face) > 0
    g = pygltflib.GLTF2().load(str(tmp_path / "out" / "template.glb"))
    assert {m.name for m in g.meshes} == {"head", "eyeLeft"}


def test_head_without_arkit_names_is_refused_naming_the_file(tmp_path):
    src = tmp_path / "plain.glb"
    make_head_glb(src, names=["notAnArkitShape"])
    with pytest.raises(GltfError, match=r"plain\.glb.*ARKit"):
        build_template(src, tmp_path / "out")
    assert not (tmp_path / "out" / "template.glb").exists()


def test_head_missing_speech_shapes_is_refused(tmp_path):
    src = tmp_path / "nojaw.glb"
    make_head_glb(src, names=["eyeBlinkLeft", "eyeBlinkRight", "mouthPucker"])
    with pytest.raises(GltfError, match=r"nojaw\.glb.*jawOpen"):
        build_template(src, tmp_path / "out")


@pytest.mark.parametrize("content", [b"", b"glTF\x02\x00\x00\x00garbage", b"\x00" * 100, b'{"asset": {"version": "2.0"}}'])
def test_malformed_glb_is_refused_naming_the_file(tmp_path, content):
    src = tmp_path / "broken.glb"
    src.write_bytes(content)
    with pytest.raises(GltfError, match=r"broken\.glb"):
        build_template(src, tmp_path / "out")


def test_load_template_explains_how_to_make_one(tmp_path):
    with pytest.raises(FileNotFoundError, match="facepolicy template"):
        load_template(tmp_path)


def test_cli_writes_the_asset(tmp_path):
    from facepolicy.cli import main

    assert main(["template", "--out", str(tmp_path / "t")]) == 0
    assert load_template(tmp_path / "t").neutral.shape == (2694, 3)
    bad = tmp_path / "bad.glb"
    bad.write_bytes(b"nope")
    assert main(["template", "--glb", str(bad), "--out", str(tmp_path / "u")]) == 2
