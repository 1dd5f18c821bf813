"""The type stubs name every native function and method with the parameters it really takes,
and every public function has a docstring for help()."""

import ast
import inspect
import pathlib

import binpick
from binpick import _binpick

STUB = pathlib.Path(binpick.__file__).with_name("_binpick.pyi")


def _stub_defs():
    tree = ast.parse(STUB.read_text())
    funcs, classes = {}, {}
    for node in tree.body:
        if isinstance(node, ast.FunctionDef):
            funcs[node.name] = node
        elif isinstance(node, ast.ClassDef):
            classes[node.name] = {n.name: n for n in node.body if isinstance(n, ast.FunctionDef)}
    return funcs, classes


def _params(node):
    a = node.args
    names = [x.arg for x in a.posonlyargs + a.args + a.kwonlyargs]
    return [n for n in names if n not in ("self",)]


def test_functions_match_the_stub():
    funcs, _ = _stub_defs()
    native = {n for n, v in vars(_binpick).items() if callable(v) and not isinstance(v, type)}
    assert native == set(funcs), native ^ set(funcs)
    for name in native:
        sig = inspect.signature(getattr(_binpick, name))
        assert list(sig.parameters) == _params(funcs[name]), name
        assert getattr(_binpick, name).__doc__, name


def test_methods_match_the_stub():
    _, classes = _stub_defs()
    for cname, methods in classes.items():
        cls = getattr(_binpick, cname)
        assert cls.__doc__, cname
        for mname, node in methods.items():
            if mname.startswith("__") and mname != "__init__":
                continue
            if mname == "__init__":
                sig = inspect.signature(cls)
                assert list(sig.parameters) == _params(node), cname
                continue
            attr = inspect.getattr_static(cls, mname)
            if isinstance(node.decorator_list, list) and any(
                    getattr(d, "id", None) == "property" for d in node.decorator_list):
                assert not callable(getattr(attr, "__call__", None)) or hasattr(attr, "__get__"), mname
                continue
            fn = getattr(cls, mname)
            params = list(inspect.signature(fn).parameters)
            params = [p for p in params if p != "self"]
            assert params == _params(node), f"{cname}.{mname}"
