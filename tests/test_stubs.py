"""The type stubs (python/skelfuse/_core.pyi) say exactly what the extension has: every public name,
and for functions and constructors the same parameter names in the same order."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import skelfuse._core as core

STUB = Path(__file__).resolve().parent.parent / "python" / "skelfuse" / "_core.pyi"
ALIASES = {"F32", "F64", "U8", "I32", "I64", "U32"}


def stub_tree():
    return ast.parse(STUB.read_text())


def stub_names() -> dict[str, ast.AST]:
    out = {}
    for node in stub_tree().body:
        if isinstance(node, (ast.FunctionDef, ast.ClassDef)):
            out[node.name] = node
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            out[node.target.id] = node
        elif isinstance(node, ast.Assign):
            for t in node.targets:
                if isinstance(t, ast.Name) and t.id not in ALIASES:
                    out[t.id] = node
    return out


def params(fn: ast.FunctionDef) -> list[str]:
    a = fn.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    return [n for n in names if n != "self"]


def runtime_params(obj) -> list[str] | None:
    sig = getattr(obj, "__text_signature__", None)
    if not sig:
        return None
    s = inspect.signature(obj)
    return [p for p in s.parameters if p not in ("self", "$self", "cls")]


def test_every_public_name_is_in_the_stub_and_back():
    public = {n for n in dir(core) if not n.startswith("_")}
    stubbed = {n for n in stub_names() if not n.startswith("_")}
    assert public - stubbed == set(), f"missing from _core.pyi: {sorted(public - stubbed)}"
    assert stubbed - public == set(), f"in _core.pyi but not in the extension: {sorted(stubbed - public)}"


def test_parameter_lists_match():
    names = stub_names()
    for name, node in names.items():
        obj = getattr(core, name)
        if isinstance(node, ast.FunctionDef):
            want = runtime_params(obj)
            if want is not None:
                assert params(node) == want, f"{name}: stub {params(node)} vs extension {want}"
        elif isinstance(node, ast.ClassDef):
            init = next((f for f in node.body if isinstance(f, ast.FunctionDef) and f.name == "__init__"), None)
            want = runtime_params(obj)
            if init is not None and want is not None:
                assert params(init) == want, f"{name}(): stub {params(init)} vs extension {want}"
            for f in node.body:
                if isinstance(f, ast.FunctionDef) and not f.name.startswith("__"):
                    assert hasattr(obj, f.name), f"{name}.{f.name} is in the stub but not in the extension"
