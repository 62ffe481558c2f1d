"""What `benchmarks/gpu_suite.sh` carries to a GPU machine without network: `.gpu/wheels.tar.xz` and `.gpu/gl/`.

    python benchmarks/gpu_bundle.py          # `make gpu-bundle`; needs the package registries, about 5 minutes

The wheels are those `gpu_wheels.txt` lists, for CPython 3.12 on x86-64 Linux, and this plugin's own. The device
tool carries at most 64 MiB with the working tree, and the wheels alone are about 94 MB, so each wheel is stored
uncompressed (xz then compresses its contents, not deflate's output: about 54 MB in all) and gymnasium-robotics
loses the Adroit hand's meshes (13 MB; Kitchen does not load them). `gl/` holds the EGL loaders that MuJoCo's
offscreen rendering needs there (the device tool's README), fetched with apt-get where this machine has it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tarfile
import tempfile
import zipfile
from pathlib import Path

from tqdm import tqdm

REPO = Path(__file__).resolve().parents[1]
BUNDLE = REPO / ".gpu"
WHEEL_LIST = Path(__file__).with_name("gpu_wheels.txt")
# Files of a wheel that the suite never loads, by path prefix inside the wheel.
DROPPED = ("gymnasium_robotics/envs/assets/adroit_hand/",)
GL_PACKAGES = ("libvulkan1", "libegl1", "libglvnd0", "libopengl0", "libgl1", "libglx0", "libgles2")
PLATFORMS = (
    "manylinux_2_28_x86_64",
    "manylinux_2_27_x86_64",
    "manylinux_2_17_x86_64",
    "manylinux2014_x86_64",
    "manylinux1_x86_64",
)
# What may travel beside a working tree of a few MB.
MAX_BUNDLE_MIB = 58


def requirements() -> list[str]:
    lines = (line.split("#")[0].strip() for line in WHEEL_LIST.read_text().splitlines())
    return [line for line in lines if line]


def download_wheels(dest: Path) -> list[Path]:
    pip = [sys.executable, "-m", "pip"]
    target = ["--python-version", "3.12", "--implementation", "cp"]
    target += [arg for platform in PLATFORMS for arg in ("--platform", platform)]
    download = [*pip, "download", "--quiet", "--no-deps", "--only-binary=:all:", *target, "-d", str(dest)]
    subprocess.run([*download, *requirements()], check=True)
    subprocess.run(
        [*pip, "wheel", "--quiet", "--no-deps", "--no-build-isolation", "-w", str(dest), str(REPO)],
        check=True,
    )
    return sorted(dest.glob("*.whl"))


def stored_wheel(wheel: Path, dest: Path) -> Path:
    """``wheel`` rewritten uncompressed into ``dest``, without the DROPPED files (nor their RECORD lines)."""
    target = dest / wheel.name
    with zipfile.ZipFile(wheel) as src, zipfile.ZipFile(target, "w", zipfile.ZIP_STORED) as dst:
        for info in src.infolist():
            if info.filename.startswith(DROPPED):
                continue
            data = src.read(info.filename)
            if info.filename.endswith(".dist-info/RECORD"):
                kept = [line for line in data.decode().splitlines() if not line.startswith(DROPPED)]
                data = ("\n".join(kept) + "\n").encode()
            dst.writestr(info, data, compress_type=zipfile.ZIP_STORED)
    return target


def pack(wheels: list[Path], archive: Path) -> Path:
    """The wheels, stored uncompressed, in one xz-compressed tar at ``archive``."""
    archive.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp, tarfile.open(archive, "w:xz") as tar:
        for wheel in tqdm(wheels, desc="packing wheels"):
            tar.add(stored_wheel(wheel, Path(tmp)), arcname=wheel.name)
    return archive


def download_gl(dest: Path) -> None:
    dest.mkdir(parents=True, exist_ok=True)
    lists = Path(tempfile.mkdtemp())
    (lists / "partial").mkdir()
    options = ["-oAPT::Architecture=amd64", "-oAPT::Architectures=amd64", f"-oDir::State::Lists={lists}"]
    subprocess.run(["apt-get", *options, "update", "-qq"], check=True)
    subprocess.run(["apt-get", *options, "download", *GL_PACKAGES], check=True, cwd=dest)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--out", type=Path, default=BUNDLE)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        archive = pack(download_wheels(Path(tmp)), args.out / "wheels.tar.xz")
    mib = archive.stat().st_size / 2**20
    if mib > MAX_BUNDLE_MIB:
        raise SystemExit(
            f"{archive}: {mib:.1f} MiB, over the {MAX_BUNDLE_MIB} MiB that can travel with the tree"
        )
    download_gl(args.out / "gl")
    print(f"{archive}: {mib:.1f} MiB; EGL packages in {args.out / 'gl'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
