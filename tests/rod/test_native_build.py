"""The fused kernels' build cache: what its key depends on (no compiler needed)."""

from __future__ import annotations

from pathlib import Path

from jaxiil.rod.native import build


def _name(tmp_path: Path, source: str = "int f() { return 1; }", version: str = "g++ 12") -> str:
    src = tmp_path / "k.cc"
    src.write_text(source)
    ffi = tmp_path / "ffi"
    (ffi / "xla" / "ffi" / "api").mkdir(parents=True, exist_ok=True)
    (ffi / "xla" / "ffi" / "api" / "ffi.h").write_text("// ffi")
    return build.library_name("lib", version, (src,), (tmp_path, ffi))


def test_the_key_changes_with_source_compiler_and_processor(tmp_path, monkeypatch):
    base = _name(tmp_path)
    assert base == _name(tmp_path)  # deterministic
    assert base != _name(tmp_path, source="int f() { return 2; }")
    assert base != _name(tmp_path, version="g++ 13")
    (tmp_path / "extra.h").write_text("#define X 1")  # a header beside the sources counts
    with_header = _name(tmp_path)
    assert with_header != base
    # a cache shared with a machine of another processor must not hand it this -march=native
    # binary (illegal instructions there)
    monkeypatch.setattr(build, "_processor", lambda: b"another cpu without avx512")
    assert _name(tmp_path) != with_header


def test_processor_identity_is_read():
    ident = build._processor()
    assert isinstance(ident, bytes) and len(ident) > 0
