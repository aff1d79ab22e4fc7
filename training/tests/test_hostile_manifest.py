"""Hostile and broken model folders, built here: every file a manifest names resolves inside the
folder, the template's own hash is required and checked, and a malformed manifest is refused with
a message naming the file and the field, never a raw traceback."""
import hashlib
import json
import os
import re
from pathlib import Path

import pytest

from facepolicy.contract.manifest import Contract, ManifestError, read_manifest
from facepolicy.template import SHIPPED_TEMPLATE

DEFAULT = json.loads((SHIPPED_TEMPLATE / "manifest.json").read_text())
# Every file the shipped manifest names (its closure detector and pose, and its articulation
# weights, when it has them).
FILES = tuple([g["file"] for g in DEFAULT["graphs"].values()] + ["template.glb", "golden/index.json"]
              + ([DEFAULT["closure"]["pose"]["file"]] if "closure" in DEFAULT else [])
              + ([DEFAULT["articulation"]["weights"]["file"]] if "articulation" in DEFAULT else []))


def sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def make_model(root: Path, edit=None) -> Path:
    """A small model folder: models/default's manifest over stand-in files, hashes correct;
    `edit(manifest, folder)` alters it before it is written."""
    folder = root / "model"
    (folder / "golden").mkdir(parents=True)
    m = json.loads(json.dumps(DEFAULT))
    m["files"] = {}
    # A pose and weights of the right sizes (zeros), so that the graphs are what onnxruntime trips on.
    sized = {DEFAULT.get("closure", {}).get("pose", {}).get("file"): 16,
             DEFAULT.get("articulation", {}).get("weights", {}).get("file"): 4}
    for name in FILES:
        data = bytes(DEFAULT["vertex_count"] * sized[name]) if name in sized else f"stand-in for {name}\n".encode()
        (folder / name).write_bytes(data)
        m["files"][name] = sha(data)
    m["template"]["sha256"] = m["files"]["template.glb"]
    (root / "outside.onnx").write_bytes(b"not part of the model\n")
    if edit is not None:
        edit(m, folder)
    (folder / "manifest.json").write_text(json.dumps(m))
    return folder


def refused(folder: Path, *patterns: str) -> str:
    with pytest.raises(ManifestError) as info:
        read_manifest(folder)
    msg = str(info.value)
    assert str(folder / "manifest.json") in msg or str(folder) in msg, msg
    for p in patterns:
        assert re.search(p, msg), f"{p!r} not in {msg!r}"
    return msg


def test_the_stand_in_folder_and_the_shipped_model_load(tmp_path):
    m = read_manifest(make_model(tmp_path))
    assert Contract.from_manifest(m).lookahead_samples == 6668
    shipped = read_manifest(SHIPPED_TEMPLATE)
    assert Contract.from_manifest(shipped).ddim_steps == shipped["scheduler"]["ddim_steps"]


def _graph(value, listed=True):
    def edit(m, folder):
        m["graphs"]["denoiser"]["file"] = value
        if listed:
            m["files"][value] = sha(b"not part of the model\n")
    return edit


@pytest.mark.parametrize("value,defect", [
    ("../outside.onnx", r"has a '\.\.' component, which leaves the model folder"),
    ("golden/../../outside.onnx", r"has a '\.\.' component"),
    ("/etc/passwd", r"is an absolute path"),
    ("//host/share/denoiser.onnx", r"is an absolute path"),
    ("..\\outside.onnx", r"contains a backslash"),
    ("\\\\host\\share\\denoiser.onnx", r"contains a backslash"),
    ("https://evil.example/denoiser.onnx", r"is a URL"),
    ("data:application/octet-stream;base64,AAAA", r"is a URL"),
    ("file:///etc/passwd", r"is a URL"),
    ("C:/Windows/denoiser.onnx", r"drive or scheme"),
    ("%2e%2e/outside.onnx", r"once percent-decoded \('\.\./outside\.onnx'\) has a '\.\.' component"),
    ("%2E%2E%2Foutside.onnx", r"once percent-decoded \('\.\./outside\.onnx'\)"),
    ("%252e%252e/outside.onnx", r"once percent-decoded \('\.\./outside\.onnx'\)"),
    ("%5c%5chost%5cx.onnx", r"once percent-decoded .* contains a backslash"),
    ("https%3a//evil.example/x.onnx", r"once percent-decoded .* is a URL"),
    ("denoiser%20copy.onnx", r"contains percent-escapes"),
    ("", r"is empty"),
    ("deno\x00iser.onnx", r"control character"),
])
def test_a_graph_path_that_leaves_the_folder_is_refused(tmp_path, value, defect):
    msg = refused(make_model(tmp_path, _graph(value)), r"field graphs\.denoiser\.file is ", defect)
    assert repr(value) in msg


@pytest.mark.parametrize("field", ["template", "golden"])
def test_template_and_golden_paths_are_checked_too(tmp_path, field):
    def edit(m, folder):
        m[field]["file"] = "../outside.onnx"
    refused(make_model(tmp_path, edit), rf"field {field}\.file is '\.\./outside\.onnx', which has a '\.\.' component")


def test_a_files_key_that_leaves_the_folder_is_refused(tmp_path):
    def edit(m, folder):
        m["files"]["../outside.onnx"] = sha(b"not part of the model\n")
    refused(make_model(tmp_path, edit), r"field files \(key '\.\./outside\.onnx'\)", r"'\.\.' component")


def test_a_manifest_symlinked_from_outside_is_refused(tmp_path):
    folder = make_model(tmp_path)
    (tmp_path / "elsewhere.json").write_bytes((folder / "manifest.json").read_bytes())
    (folder / "manifest.json").unlink()
    os.symlink(tmp_path / "elsewhere.json", folder / "manifest.json")
    refused(folder, r"manifest\.json: a symlink to .*elsewhere\.json, outside the model folder")


def test_a_graph_that_is_not_a_string_is_refused(tmp_path):
    refused(make_model(tmp_path, _graph(["denoiser.onnx"], listed=False)),
            r"field graphs\.denoiser\.file is a list, expected a string")


def test_symlinks_out_of_the_folder_are_refused(tmp_path):
    def edit(m, folder):
        os.symlink(tmp_path / "outside.onnx", folder / "link.onnx")
        m["graphs"]["denoiser"]["file"] = "link.onnx"
        m["files"]["link.onnx"] = sha(b"not part of the model\n")
    refused(make_model(tmp_path, edit), r"field graphs\.denoiser\.file is 'link\.onnx', a symlink to .*outside\.onnx, "
                                         r"outside the model folder")


def test_a_symlinked_directory_out_of_the_folder_is_refused(tmp_path):
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "x.onnx").write_bytes(b"x")

    def edit(m, folder):
        os.symlink(elsewhere, folder / "sub")
        m["files"]["sub/x.onnx"] = sha(b"x")
    refused(make_model(tmp_path, edit), r"field files \(key 'sub/x\.onnx'\) is 'sub/x\.onnx', a symlink to .*elsewhere")


def test_a_symlink_inside_the_folder_is_fine(tmp_path):
    def edit(m, folder):
        os.symlink("denoiser.onnx", folder / "alias.onnx")
        m["graphs"]["denoiser"]["file"] = "alias.onnx"
        m["files"]["alias.onnx"] = m["files"]["denoiser.onnx"]
    read_manifest(make_model(tmp_path, edit))


def test_the_template_hash_is_required(tmp_path):
    def edit(m, folder):
        del m["template"]["sha256"]
    refused(make_model(tmp_path, edit), r"field template\.sha256 is missing")

    def bad(m, folder):
        m["template"]["sha256"] = "abc"
    refused(make_model(tmp_path / "2", bad), r"field template\.sha256 is 'abc', expected a sha256")


def test_a_tampered_template_left_out_of_files_does_not_load(tmp_path):
    def edit(m, folder):
        del m["files"]["template.glb"]
        (folder / "template.glb").write_bytes(b"tampered\n")
    refused(make_model(tmp_path, edit), r"template\.glb: sha256 .* does not match the manifest's template\.sha256")


def test_the_template_hash_and_files_must_agree(tmp_path):
    def edit(m, folder):
        m["template"]["sha256"] = "0" * 64
    refused(make_model(tmp_path, edit), r"field template\.sha256 .* and files\['template\.glb'\] .* disagree")


def test_a_missing_template_file_is_named(tmp_path):
    def edit(m, folder):
        del m["files"]["template.glb"]
        (folder / "template.glb").unlink()
    refused(make_model(tmp_path, edit), r"field template\.file names template\.glb, which is missing")


def _write(folder_root: Path, text: bytes) -> Path:
    folder = folder_root / "model"
    folder.mkdir(parents=True)
    (folder / "manifest.json").write_bytes(text)
    return folder


@pytest.mark.parametrize("text,pattern", [
    (b"", r"manifest\.json: not valid JSON"),
    (b"{\"schema_version\": 2,", r"manifest\.json: not valid JSON"),
    (b"\xff\xfe\x00garbage", r"manifest\.json: not UTF-8 text"),
    (b"[1, 2, 3]", r"manifest\.json: the top level is a list, expected a JSON object"),
    (b"\"a string\"", r"manifest\.json: the top level is a string \(\"a string\"\), expected a JSON object"),
    (b"[" * 100000 + b"]" * 100000, r"manifest\.json: (not valid JSON|nested too deeply)"),
])
def test_not_a_manifest(tmp_path, text, pattern):
    refused(_write(tmp_path, text), pattern)


def _del(path):
    def edit(m, folder):
        *head, last = path.split(".")
        node = m
        for k in head:
            node = node[k]
        del node[last]
    return edit


def _set(path, value):
    def edit(m, folder):
        *head, last = path.split(".")
        node = m
        for k in head:
            node = node[int(k)] if isinstance(node, list) else node[k]
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value
    return edit


def _digest(value):
    def edit(m, folder):
        m["files"]["denoiser.onnx"] = value
    return edit


@pytest.mark.parametrize("edit,pattern", [
    (_set("schema_version", "1"), r"schema_version '1', this code reads 1, 2, 3 and 4"),
    (_set("schema_version", 5), r"schema_version 5, this code reads 1, 2, 3 and 4"),
    (_set("schema_version", True), r"schema_version True"),
    (_del("schema_version"), r"schema_version None"),
    (_del("windows"), r"field windows\.horizon is missing"),
    (_del("windows.audio_left"), r"field windows\.audio_left is missing"),
    (_set("windows", [1, 2]), r"field windows\.horizon is missing"),
    (_set("windows", 5), r"field windows is a number \(5\), expected an object"),
    (_set("windows.horizon", "16"), r"field windows\.horizon is a string \(\"16\"\), expected an integer"),
    (_set("windows.horizon", 16.5), r"field windows\.horizon is a number \(16\.5\), expected an integer"),
    (_set("windows.n_obs", 0), r"field windows\.n_obs is 0, expected a value in \[1, 4096\]"),
    (_set("windows.n_act", 40), r"windows\.n_obs \(8\) and windows\.n_act \(40\) do not fit windows\.horizon"),
    (_set("vertex_count", 10**12), r"field vertex_count is 1000000000000, expected a value in \[1, 1000000\]"),
    (_set("windows.audio_window", 10**400), r"field windows\.audio_window is 1{1}0{400}, expected a value in \[1, 960000\]"),
    (_set("scheduler.ddim_steps", 101), r"field scheduler\.ddim_steps is 101, expected a value in \[1, 100\]"),
    (_set("fps", None), r"field fps is null, expected a number"),
    (_set("fps", float("nan")), r"field fps is a number \(NaN\), expected a number \(finite\)"),
    (_set("fps", -30), r"field fps is -30\.0, expected a value > 0"),
    (_set("sample_rate", True), r"field sample_rate is a boolean \(true\), expected an integer"),
    (_del("actions.eps"), r"field actions\.eps is missing"),
    (_del("scheduler.ddim_steps"), r"field scheduler\.ddim_steps is missing"),
    (_set("scheduler.alphas_cumprod", [0.5]), r"field scheduler\.alphas_cumprod has 1 values, but scheduler\.train_timesteps is 100"),
    (_set("scheduler.alphas_cumprod.3", "x"), r"field scheduler\.alphas_cumprod\.3 is a string"),
    (_set("scheduler.alphas_cumprod.3", 2.0), r"field scheduler\.alphas_cumprod\.3 is 2\.0, expected a value in \(0, 1\]"),
    (_set("scheduler.timesteps.2", [99, 500]), r"field scheduler\.timesteps\.2\.1 is 500, expected a value in \[0, 99\]"),
    (_set("scheduler.timesteps.x", [99]), r"field scheduler\.timesteps has the key 'x'"),
    (_set("scheduler.initial_noise_scale", "half"), r"field scheduler\.initial_noise_scale is a string"),
    (_del("graphs.denoiser"), r"field graphs\.denoiser\.file is missing"),
    (_set("graphs", None), r"field graphs is null, expected an object"),
    (_del("template"), r"field template\.file is missing"),
    (_del("files"), r"field files is missing"),
    (_set("files", ["denoiser.onnx"]), r"field files is a list, expected an object"),
    (_digest(12), r"field files\['denoiser\.onnx'\] is a number \(12\), expected a sha256"),
    (_digest("DEADBEEF"), r"field files\['denoiser\.onnx'\] is a string \(\"DEADBEEF\"\), expected a sha256"),
])
def test_malformed_manifests_name_the_field(tmp_path, edit, pattern):
    refused(make_model(tmp_path, edit), r"manifest\.json: ", pattern)


def test_broken_model_folder_in_the_cli_is_a_message(tmp_path, capsys):
    from facepolicy.cli import main

    folder = make_model(tmp_path, _graph("%2e%2e/outside.onnx"))
    wav = tmp_path / "a.wav"
    import numpy as np
    import soundfile as sf

    sf.write(wav, np.zeros(16000, np.float32), 16000)
    assert main(["animate", str(wav), "-o", str(tmp_path / "a.npz"), "--model", str(folder)]) == 2
    err = capsys.readouterr().err
    assert "field graphs.denoiser.file is '%2e%2e/outside.onnx'" in err and "Traceback" not in err


def test_a_template_not_named_template_glb_is_refused_at_load(tmp_path):
    from facepolicy.contract.runtimes import OnnxRuntime

    def edit(m, folder):
        m["template"]["file"] = "NOTICE"  # hashed, but load_template would read the folder's template.glb
        (folder / "NOTICE").write_bytes(b"x")
        m["files"]["NOTICE"] = m["template"]["sha256"] = sha(b"x")
        del m["files"]["template.glb"]
    with pytest.raises(ManifestError, match=r"field template\.file is 'NOTICE'; the template must be a file named template\.glb"):
        OnnxRuntime(make_model(tmp_path, edit))


def test_a_graph_onnxruntime_cannot_load_is_named(tmp_path):
    from facepolicy.contract.runtimes import OnnxRuntime

    folder = make_model(tmp_path)
    for f in ("template.glb", "regions.json"):
        (folder / f).write_bytes((SHIPPED_TEMPLATE / f).read_bytes())
    m = json.loads((folder / "manifest.json").read_text())
    m["files"]["template.glb"] = m["template"]["sha256"] = sha((folder / "template.glb").read_bytes())
    m["files"]["regions.json"] = sha((folder / "regions.json").read_bytes())
    (folder / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(ManifestError, match=r"audio_encoder\.onnx: onnxruntime cannot load the audio_encoder graph"):
        OnnxRuntime(folder)
