"""Fetch a source's Debian packages with `apt-get download PKG=VERSION` into the cache and unpack
them with `dpkg-deb -x`. Both steps are cached: a package already downloaded is not fetched
again, a source already unpacked is not unpacked again. Downloads land in a temporary folder and
are renamed; an unpacked tree is built under `<name>.partial` and renamed when complete, so an
interrupted run leaves nothing that looks finished."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from .sources import Source

DEFAULT_CACHE = Path("data/cache/realspeech")


class ToolMissing(RuntimeError):
    """A program the real-speech corpus needs is not installed; the message says which package."""


TOOLS = {"apt-get": "apt", "dpkg-deb": "dpkg", "ffmpeg": "ffmpeg", "espeak-ng": "espeak-ng"}


def require_tool(program: str) -> str:
    path = shutil.which(program)
    if path is None:
        raise ToolMissing(f"'{program}' not found: install the Debian package {TOOLS.get(program, program)} "
                          f"(`apt-get install {TOOLS.get(program, program)}`, or scripts/install-system.sh)")
    return path


def deb_name(package: str, version: str) -> str:
    """The file name apt-get download gives a package (an epoch's ':' is written as %3a)."""
    return f"{package}_{version.replace(':', '%3a')}_all.deb"


def download(package: str, version: str, debs: Path) -> Path:
    """The .deb of package=version in `debs`, downloaded if it is not there yet."""
    debs.mkdir(parents=True, exist_ok=True)
    existing = sorted(debs.glob(f"{package}_*.deb"))
    want = [p for p in existing if p.name.split("_")[1].replace("%3a", ":") == version]
    if want:
        return want[0]
    apt = require_tool("apt-get")
    tmp = debs / f".download-{package}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    res = subprocess.run([apt, "download", f"{package}={version}"], cwd=tmp, capture_output=True, text=True)
    got = sorted(tmp.glob("*.deb"))
    if res.returncode != 0 or not got:
        shutil.rmtree(tmp, ignore_errors=True)
        msg = (res.stderr or res.stdout).strip().splitlines()
        raise RuntimeError(f"apt-get download {package}={version} failed: {msg[-1] if msg else 'no .deb'}; check "
                           f"`apt-cache policy {package}` (the version must be available; run `apt-get update`; "
                           "non-free/contrib sources as scripts/install-system.sh adds them)")
    final = debs / got[0].name
    got[0].replace(final)
    shutil.rmtree(tmp, ignore_errors=True)
    return final


def unpacked_root(source: Source, cache: Path) -> Path:
    return cache / "unpacked" / source.name


def fetch(source: Source, cache: Path = DEFAULT_CACHE, log=print) -> Path:
    """Download and unpack every package of `source`; returns the unpacked root (all its
    packages share one tree). Cached: a complete tree is returned at once."""
    root = unpacked_root(source, cache)
    stamp = root / ".complete"
    wanted = "\n".join(f"{p}={v}" for p, v in source.packages)
    if stamp.is_file() and stamp.read_text() == wanted:
        return root
    debs = [download(p, v, cache / "debs") for p, v in source.packages]
    dpkg = require_tool("dpkg-deb")
    tmp = root.with_name(root.name + ".partial")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    for deb in debs:
        log(f"realspeech: unpacking {deb.name}")
        res = subprocess.run([dpkg, "-x", str(deb), str(tmp)], capture_output=True, text=True)
        if res.returncode != 0:
            shutil.rmtree(tmp, ignore_errors=True)
            raise RuntimeError(f"dpkg-deb -x {deb} failed: {res.stderr.strip()}; delete the file and fetch again")
    (tmp / ".complete").write_text(wanted)
    if root.exists():
        shutil.rmtree(root)
    tmp.replace(root)
    return root
