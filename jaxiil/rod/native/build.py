"""Compile the fused kernels (advance.cc and its kin) for this machine, once, into a per-user cache.

The kernel is built on first use rather than at install time because it is compiled for the
processor it runs on (`-march=native`: AVX-512 where there is AVX-512), and a wheel or an
install step cannot know that. The library's name carries a hash of the source, the compiler,
its flags, the processor's instruction-set features and the XLA FFI headers, so an edit, a
compiler or a jax upgrade, or a home directory shared with a machine of another processor
(`-march=native` code can be illegal there), builds it anew, and
several processes building at once each rename a finished file into place (never a partial
one).

Set JAXIIL_NATIVE=0 to never build or use it; JAXIIL_NATIVE_CACHE to put it elsewhere than
~/.cache/jaxiil/native.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
from pathlib import Path

SOURCE = Path(__file__).with_name("advance.cc")


class NativeUnavailable(RuntimeError):
    """The fused kernel cannot be built or loaded here (the message says why)."""


def _compiler() -> str | None:
    for name in (os.environ.get("CXX"), "c++", "g++", "clang++"):
        if name and shutil.which(name):
            return name
    return None


def _flags() -> list[str]:
    flags = ["-O3", "-std=c++17", "-shared", "-fPIC", "-fno-math-errno", "-pthread"]
    if platform.machine() in ("x86_64", "AMD64"):
        # the lanes of the kernel are 64-byte vectors: let GCC use 512-bit registers for them
        flags += ["-march=native", "-mprefer-vector-width=512"]
    else:
        flags += ["-mcpu=native"] if platform.machine() in ("aarch64", "arm64") else []
    return flags


@functools.cache
def _processor() -> bytes:
    """What `-march=native` resolves from: the CPU's model and feature flags (Linux), else the
    platform's processor string."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            wanted = ("model name", "flags", "features", "cpu part", "cpu implementer")
            seen = {}
            for line in f:
                name, _, value = line.partition(":")
                name = name.strip().lower()
                if name in wanted and name not in seen:
                    seen[name] = value.strip()
                if not line.strip() and seen:  # the first processor's block is enough
                    break
            if seen:
                return repr(sorted(seen.items())).encode()
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()}".encode()


def _cache_dir() -> Path:
    root = os.environ.get("JAXIIL_NATIVE_CACHE")
    if root:
        return Path(root)
    home = Path.home() / ".cache" / "jaxiil" / "native"
    try:
        home.mkdir(parents=True, exist_ok=True)
        if os.access(home, os.W_OK):
            return home
    except OSError:
        pass
    # no writable home (a CI container, a service account): a per-user temporary directory
    return (
        Path(tempfile.gettempdir()) / f"jaxiil-native-{os.getuid() if hasattr(os, 'getuid') else 0}"
    )


def library_path() -> Path:
    """The rod kernel's library (advance.cc), built if needed; NativeUnavailable if it cannot be."""
    return build_library("jaxiil_rod", (SOURCE,))


def library_name(
    name: str, compiler_version: str, sources: tuple[Path, ...], includes: tuple[Path, ...]
) -> str:
    """The cached library's file name: `name` and a hash of everything the binary depends on.

    Args:
      compiler_version: the compiler's `--version` text.
      sources: the C++ sources.
      includes: include directories, the FFI's last: the headers of the others are hashed,
        of the FFI's only its api/ffi.h.
    """
    key = hashlib.sha256()
    for part in (compiler_version.encode(), " ".join(_flags()).encode(), _processor()):
        key.update(part)
    for path in (*sources, *(h for d in includes[:-1] for h in sorted(d.glob("*.h")))):
        key.update(path.read_bytes())
    header = includes[-1] / "xla" / "ffi" / "api" / "ffi.h"
    key.update(header.read_bytes() if header.exists() else b"")
    return f"{name}_{key.hexdigest()[:16]}.so"


@functools.cache
def build_library(
    name: str, sources: tuple[Path, ...], include_dirs: tuple[Path, ...] = ()
) -> Path:
    """A shared library of `sources` (C++ with the XLA FFI), built once per content.

    The rod kernel's directory (rod_kernel.h) and the FFI headers are always on the include
    path; every header in `include_dirs` and in that directory is part of the cache key.
    """
    if os.environ.get("JAXIIL_NATIVE", "1") == "0":
        raise NativeUnavailable("disabled by JAXIIL_NATIVE=0")
    cxx = _compiler()
    if cxx is None:
        raise NativeUnavailable("no C++ compiler (c++, g++ or clang++) on PATH")
    import jax.ffi

    include = Path(jax.ffi.include_dir())
    includes = (SOURCE.parent, *include_dirs, include)
    try:
        version = subprocess.run(
            [cxx, "--version"], capture_output=True, text=True, check=True, timeout=30
        ).stdout
    except (OSError, subprocess.SubprocessError) as exc:
        raise NativeUnavailable(f"{cxx} --version failed: {exc}") from exc
    target = _cache_dir() / library_name(name, version, sources, includes)
    if target.exists():
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        out = Path(tmp) / target.name
        cmd = [cxx, *_flags(), *(f"-I{d}" for d in includes), *map(str, sources), "-o", str(out)]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
        except (OSError, subprocess.SubprocessError) as exc:
            raise NativeUnavailable(f"compiling {name} failed: {exc}") from exc
        if done.returncode != 0:
            tail = (done.stderr or done.stdout).strip().splitlines()[-5:]
            raise NativeUnavailable(
                f"compiling {name} failed ({' '.join(cmd)}):\n" + "\n".join(tail)
            )
        os.replace(out, target)
    return target


def register_kernels(name: str, sources: tuple[Path, ...], targets: dict[str, str]) -> str | None:
    """Build `sources` into library `name`, load it and register its FFI handlers on the CPU.

    Args:
      targets: XLA FFI target name -> the handler symbol the library exports.
    Returns:
      None on success, else why the kernels cannot run here (not the CPU, no compiler, ...).
    """
    import jax
    import jax.ffi

    if jax.default_backend() != "cpu":
        return f"the fused kernels are for the CPU (default backend: {jax.default_backend()})"
    try:
        lib = ctypes.cdll.LoadLibrary(str(build_library(name, sources)))
    except NativeUnavailable as exc:
        return str(exc)
    except OSError as exc:
        return f"loading the compiled kernel failed: {exc}"
    for target, symbol in targets.items():
        jax.ffi.register_ffi_target(target, jax.ffi.pycapsule(getattr(lib, symbol)), platform="cpu")
    return None


def cpu_threads() -> int:
    """How many threads a kernel call shares its blocks between: the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1
