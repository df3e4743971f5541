"""The house's shape: imports run one way (no cycle, no lower floor importing a higher one, lazy imports
included), a small package root, a few product presets, and an ARCHITECTURE.md that names real files."""

from __future__ import annotations

import ast
import re

import pytest

from conftest import CONF, ROOT
from styleshot.store.cache import PACKAGE_DIR, imported_modules, module_file, without_docstrings

# The floors, top first; a module sits on the first floor one of whose prefixes names it. A module may import
# its own floor's modules (without a cycle) and those of the floors below, never one above.
FLOORS = [
    ("entry points", ["styleshot.run", "styleshot.report", "styleshot.demo", "styleshot.bench"]),
    ("checks before a run", ["styleshot.validation"]),
    ("stages", ["styleshot.stages"]),
    ("grading and the store", ["styleshot.grading", "styleshot.store"]),
    ("the style reward", ["styleshot.reward"]),
    ("learners and models", ["styleshot.algos", "styleshot.discriminator"]),
    ("envs, data, targets, config, media", ["styleshot.envs", "styleshot.data", "styleshot.features", "styleshot.styles",
                                           "styleshot.config", "styleshot.media", "styleshot.stats"]),
    ("leaves", ["styleshot.choices", "styleshot.atomic", "styleshot.console", "styleshot.interrupts", "styleshot"]),
]


def module_name(path) -> str:
    return ".".join(path.relative_to(PACKAGE_DIR.parent).with_suffix("").parts).removesuffix(".__init__")


def import_graph() -> dict[str, set[str]]:
    """Every styleshot module and the styleshot modules it imports anywhere (lazy imports too)."""
    graph = {}
    for path in sorted(PACKAGE_DIR.rglob("*.py")):
        name = module_name(path)
        graph[name] = {m for m in imported_modules(ast.parse(path.read_text())) if module_file(m) and m != name}
    return graph


def floor_of(name: str) -> int:
    for index, (_, prefixes) in enumerate(FLOORS):
        if any(name == p or name.startswith(p + ".") for p in prefixes):
            return index
    raise AssertionError(f"{name} sits on no floor: add it to FLOORS")


def test_no_module_imports_one_on_a_higher_floor():
    arrows = [f"{src} -> {dst}" for src, dsts in import_graph().items() for dst in dsts if floor_of(dst) < floor_of(src)]
    assert arrows == []


def test_the_imports_have_no_cycle():
    graph, state, cycles = import_graph(), {}, []

    def visit(name, path):
        state[name] = "open"
        for dst in sorted(graph.get(name, ())):
            if state.get(dst) == "open":
                cycles.append(path[path.index(dst):] + [dst] if dst in path else [name, dst])
            elif dst not in state:
                visit(dst, path + [dst])
        state[name] = "done"

    for name in sorted(graph):
        if name not in state:
            visit(name, [name])
    assert cycles == []


def test_the_package_root_holds_at_most_fifteen_files_and_the_product_at_most_five_presets():
    root_files = sorted(p.name for p in PACKAGE_DIR.glob("*.py"))
    assert len(root_files) <= 15, root_files
    assert len(list((CONF / "lever").glob("*.yaml"))) <= 5


def test_the_fine_tune_stage_asks_the_reward_package_for_its_style_training_once():
    """stages/finetune.py builds the style training through one call into styleshot/reward/, and names no
    reward class itself; the SAC loop mixes Eq. 3 in one visible line."""
    source = ast.unparse(without_docstrings(ast.parse((PACKAGE_DIR / "stages" / "finetune.py").read_text())))
    assert source.count("build_style_training(") == 1
    assert not re.search(r"\b(StyleReward|CreditedStyleReward|GAILReward|ConditionedStyleReward|StyleTraining|"
                         r"ConstrainedStyleTraining|make_schedule)\b", source)
    sac = (PACKAGE_DIR / "algos" / "sac.py").read_text()
    assert len(re.findall(r'\["reward"\] = style\.mix\(', sac)) == 1


PATH = re.compile(r"`((?:styleshot|conf|tests|experiments)/[\w/.-]+)`")
MODULE = re.compile(r"`((?:styleshot\.)?[a-z_]+(?:\.\w+)+)")  # `styleshot.a.b`, or `a.b` where a is one of its modules


@pytest.mark.parametrize("doc", ["ARCHITECTURE.md"])
def test_every_file_and_module_the_architecture_page_names_exists(doc):
    text = (ROOT / doc).read_text()
    paths = set(PATH.findall(text))
    modules = {full for m in MODULE.findall(text) if (full := code_name(m))}
    assert paths and modules
    missing = [p for p in sorted(paths) if not (ROOT / p.rstrip("/")).exists()]
    missing += [m for m in sorted(modules) if not exists_as_module_or_attribute(m)]
    assert missing == []


CONFIG_NAMED_AS_CODE = ("reward", "discriminator", "finetune", "baseline", "evaluate")  # `finetune.probe.keep_best` is a config key
PACKAGES = ("", "stages.", "store.", "reward.", "algos.", "envs.", "media.", "discriminator.")


def code_name(name: str) -> str | None:
    """The full name of a backticked dotted name that means code: `styleshot.…`, or a module's short name (`styles.x`,
    `multitask.init_state`, `tracking.start_run`) followed by more; None for a file name or a config key such as
    `reward.alpha`."""
    if name.startswith("styleshot."):
        return name
    first, second = name.split(".")[:2]
    if second in ("py", "md", "yaml"):
        return None
    for package in PACKAGES:
        if module_file(f"styleshot.{package}{first}") is not None:
            if first in CONFIG_NAMED_AS_CODE and module_file(f"styleshot.{package}{first}.{second}") is None:
                return None
            return f"styleshot.{package}{name}"
    return None


def exists_as_module_or_attribute(dotted: str) -> bool:
    """`styleshot.a.b` is a module, or `styleshot.a` is one and defines `b` (a function or a class)."""
    parts = dotted.split(".")
    for cut in range(len(parts), 1, -1):
        if (path := module_file(".".join(parts[:cut]))) is not None:
            rest = parts[cut:]
            if not rest:
                return True
            names = {n.name for n in ast.walk(ast.parse(path.read_text()))
                     if isinstance(n, (ast.FunctionDef, ast.ClassDef))}
            return rest[0] in names
    return False
