"""The type stubs name what the extension and the package define."""

import ast
import pathlib

import emrl
from emrl import _emrl

PKG = pathlib.Path(emrl.__file__).parent


def stub_names(path):
    tree = ast.parse(path.read_text())
    out = {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            out[node.name] = None
        elif isinstance(node, ast.ClassDef):
            out[node.name] = [
                n.name for n in node.body if isinstance(n, ast.FunctionDef)
            ]
    return out


def test_extension_stubs_match():
    assert (PKG / "py.typed").exists()
    for name, members in stub_names(PKG / "_emrl.pyi").items():
        obj = getattr(_emrl, name)
        for m in members or []:
            assert hasattr(obj, m), f"{name}.{m}"


def test_package_stubs_match():
    for name in stub_names(PKG / "__init__.pyi"):
        assert hasattr(emrl, name), name
    for name in emrl.__all__:
        assert hasattr(emrl, name)
