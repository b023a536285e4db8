"""The type stub (`vservo/_vservo.pyi`) describes the module as it is: the same functions
with the same parameters and defaults, the same classes with the same members."""

import ast
import inspect
import sys
from pathlib import Path

import vservo
from vservo import _vservo

STUB = Path(vservo.__file__).with_name("_vservo.pyi")


def stub_tree():
    return ast.parse(STUB.read_text())


def parameters(node):
    args = node.args
    names = [a.arg for a in args.posonlyargs + args.args + args.kwonlyargs]
    defaults = [None] * (len(args.posonlyargs + args.args) - len(args.defaults)) + args.defaults
    defaults += args.kw_defaults
    return [(n, None if d is None else ast.literal_eval(d)) for n, d in zip(names, defaults)]


def runtime_parameters(function, skip_self=False):
    out = []
    for p in inspect.signature(function).parameters.values():
        if skip_self and p.name == "self":
            continue
        out.append((p.name, None if p.default is inspect.Parameter.empty else p.default))
    return out


def test_the_stub_is_installed_with_the_package():
    assert STUB.is_file()
    assert Path(vservo.__file__).with_name("py.typed").is_file()


def test_functions_match_the_stub():
    functions = {n.name: n for n in stub_tree().body if isinstance(n, ast.FunctionDef)}
    assert set(functions) == {"estimate", "estimate_batch", "crlb"}
    for name, node in functions.items():
        assert parameters(node) == runtime_parameters(getattr(_vservo, name)), name


def test_classes_match_the_stub():
    classes = {n.name: n for n in stub_tree().body if isinstance(n, ast.ClassDef)}
    assert set(classes) == {"EstimateError", "AlternativePose", "PoseEstimate", "PoseBound", "Ekf"}
    for name, node in classes.items():
        runtime = getattr(_vservo, name)
        members = {n.name: n for n in node.body if isinstance(n, ast.FunctionDef)}
        public = {m for m in dir(runtime) if not m.startswith("_")}
        if name == "EstimateError":
            assert issubclass(runtime, ValueError)
            continue
        assert set(members) - {"__new__"} == public, name
        for member, fn in members.items():
            if member == "__new__":
                if sys.version_info < (3, 10):
                    continue  # abi3 classes carry their signature from CPython 3.10 on
                assert parameters(fn)[1:] == runtime_parameters(runtime), name
            elif any(isinstance(d, ast.Name) and d.id == "property" for d in fn.decorator_list):
                assert inspect.isdatadescriptor(getattr(runtime, member)), (name, member)
            else:
                assert parameters(fn)[1:] == runtime_parameters(getattr(runtime, member), skip_self=True), (name, member)


def test_every_name_the_package_exports_is_in_the_stub():
    tree = stub_tree()
    names = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
    names |= {t.id for n in tree.body if isinstance(n, ast.AnnAssign) for t in [n.target]}
    assert set(vservo.__all__) <= names
