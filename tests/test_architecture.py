"""docs/architecture.md stays true: the import rules it states are the imports the code has.

The rules table of that page (between the `<!-- import-rules -->` markers) is read here, and
every module of the three packages is parsed with `ast` (imports inside functions included, so
a lazy import cannot hide a dependency). Each module belongs to the row with the longest
matching prefix; it may import only the harness modules its row lists, and a row marked
ROS-free may import neither rclpy nor any message or ROS client package.
"""
import ast
import pathlib
import re

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "architecture.md"
PACKAGES = ("act_sim_node", "act_policy_node", "act_eval_orchestrator")
#: Top-level modules that make a module depend on ROS 2 (client library, messages, tooling).
ROS_MODULES = {"rclpy", "builtin_interfaces", "sensor_msgs", "std_msgs", "std_srvs", "rosgraph_msgs",
               "rcl_interfaces", "geometry_msgs", "ament_index_python"}


def read_rules():
    text = DOC.read_text(encoding="utf-8")
    block = re.search(r"<!-- import-rules -->(.*?)<!-- /import-rules -->", text, re.S)
    assert block, "docs/architecture.md lost its import-rules table"
    rules = {}
    for line in block.group(1).splitlines():
        cells = [c.strip().strip("`") for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or not cells[0].startswith("act_"):
            continue
        allowed = {a.strip().strip("`") for a in cells[1].split(",") if a.strip()}
        rules[cells[0]] = (allowed, cells[2].lower() == "yes")
    return rules


def package_modules():
    for package in PACKAGES:
        base = ROOT / "src" / package
        for path in sorted((base / package).rglob("*.py")):
            rel = path.relative_to(base).with_suffix("")
            parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
            yield ".".join(parts), path


def imports_of(module: str, path: pathlib.Path):
    """Absolute names of everything `path` imports (relative imports resolved)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for alias in node.names:
                yield alias.name
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module
            # `from pkg import sub` may import a submodule: count the fully named target too.
            yield name
            for alias in node.names:
                yield f"{name}.{alias.name}"


def row_of(module: str, rules):
    matches = [p for p in rules if module == p or module.startswith(p + ".")]
    return max(matches, key=len) if matches else None


def _is_harness_module(name: str) -> bool:
    return name.split(".")[0] in PACKAGES


def _allowed(name: str, allowed) -> bool:
    return any(name == a or name.startswith(a + ".") for a in allowed)


def test_every_module_has_a_rule():
    rules = read_rules()
    assert rules, "no rules parsed from docs/architecture.md"
    orphans = [m for m, _ in package_modules() if row_of(m, rules) is None]
    assert not orphans, f"modules without a row in docs/architecture.md: {orphans}"


@pytest.mark.parametrize("module,path", list(package_modules()), ids=lambda v: str(v))
def test_imports_follow_the_documented_rules(module, path):
    rules = read_rules()
    row = row_of(module, rules)
    allowed, ros_free = rules[row]
    bad = set()
    for name in imports_of(module, path):
        if _is_harness_module(name):
            # `from act_x.core import y`: the module path `act_x.core` decides, or its child.
            if not (_allowed(name, allowed) or _allowed(name.rsplit(".", 1)[0], allowed)):
                bad.add(name)
        elif ros_free and name.split(".")[0] in ROS_MODULES:
            bad.add(name)
    # Drop the `pkg.name` twins of an allowed `pkg` (from-imports of plain attributes).
    bad = {b for b in bad if not _allowed(b.rsplit(".", 1)[0], allowed) or b.split(".")[0] in ROS_MODULES}
    assert not bad, (f"{module} (row {row!r} of docs/architecture.md) imports {sorted(bad)}; "
                     f"allowed: {sorted(allowed)}{', ROS-free' if ros_free else ''}")


def test_the_rules_keep_the_layering():
    """The table itself keeps the architecture: nothing imports the orchestrator from another
    package, the sim package imports no other harness package, cores are ROS-free, and the
    policy nodes never import training code."""
    rules = read_rules()
    for row, (allowed, ros_free) in rules.items():
        if not row.startswith("act_eval_orchestrator"):
            assert not any(a.startswith("act_eval_orchestrator") for a in allowed), row
        if row.startswith("act_sim_node"):
            assert all(a.startswith("act_sim_node") for a in allowed), row
        if ".core" in row:
            assert ros_free, f"{row}: a core must be ROS-free"
            # a core imports cores and the ROS-free rows of the contract only
            assert all(".core" in a or (a in rules and rules[a][1]) for a in allowed), row
    assert not any(a.startswith("act_policy_node.training") for a in rules["act_policy_node"][0])


def import_graph():
    """{module: harness modules it imports} over the three packages (lazy imports included),
    each import resolved to the module it names (`from pkg import name` -> pkg.name when that is
    a module, else pkg)."""
    modules = dict(package_modules())
    graph = {}
    for module, path in modules.items():
        targets = set()
        for name in imports_of(module, path):
            while name and name not in modules:
                name = name.rpartition(".")[0]
            if name and name != module and name.split(".")[0] in PACKAGES \
                    and not module.startswith(name + "."):   # a package's own __init__ is no edge
                targets.add(name)
        graph[module] = targets
    return graph


def import_cycles(graph):
    """Every strongly connected set of modules of more than one (Tarjan), sorted."""
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(cycles)


def test_no_import_circle():
    """No module reaches itself through imports, lazy ones included: a lazy import that hides
    a circle is a layering fault (cut it with a module both sides can import)."""
    assert import_cycles(import_graph()) == []


def test_the_circle_finder_finds_a_circle():
    assert import_cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]
