"""``bt-companion tree validate|show|dot FILE``: check, print and draw tree files."""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import py_trees

from bt_companion.errors import UserError
from bt_companion.tree.loader import LoadedTree, load_tree


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("tree", help="validate, show or draw a tree file")
    actions = parser.add_subparsers(dest="tree_action", metavar="ACTION", required=True)
    for name, helptext in (("validate", "load the tree; print OK or the first error"),
                           ("show", "print the tree as unicode with its port wiring"),
                           ("dot", "write the tree as Graphviz DOT (or PNG/SVG when graphviz is installed)")):
        sub = actions.add_parser(name, help=helptext)
        sub.add_argument("file", help="a tree YAML file, or the name of an installed tree")
        sub.add_argument("--tree", default=None, help="a tree of the file other than its main")
        if name == "dot":
            sub.add_argument("-o", "--output", default=None,
                             help="output file: .dot (default: stdout), .png or .svg (need graphviz's dot)")
        sub.set_defaults(func=run)


def _load(args: argparse.Namespace) -> LoadedTree:
    return load_tree(args.file, tree=args.tree)


def _wiring(tree: LoadedTree) -> str:
    lines = []
    for link in tree.links:
        arrow = "<-" if link.direction == "in" else "->"
        target = "literal" if link.literal else link.key
        lines.append(f"  {link.node_path}.{link.port} {arrow} {target}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    tree = _load(args)
    if args.tree_action == "validate":
        n_nodes = sum(1 for _ in tree.root.iterate())
        print(f"OK {tree.source}: tree '{tree.name}', {n_nodes} nodes, {len(tree.skills)} skills, "
              f"{len(tree.files)} file(s)")
        return 0
    if args.tree_action == "show":
        print(py_trees.display.unicode_tree(tree.root, show_status=False))
        if tree.links:
            print("ports:")
            print(_wiring(tree))
        return 0
    graph = py_trees.display.dot_tree(tree.root)
    output = args.output
    if output is None:
        print(graph.to_string())
        return 0
    path = Path(output)
    suffix = path.suffix.lower()
    if suffix not in ("", ".dot", ".gv", ".png", ".svg"):
        raise UserError(f"unknown output format '{suffix}' for {path}: use .dot, .png or .svg")
    if not path.parent.is_dir():
        raise UserError(f"cannot write {path}: folder {path.parent} does not exist")
    try:
        if suffix in ("", ".dot", ".gv"):
            path.write_text(graph.to_string(), encoding="utf-8")
        else:
            if shutil.which("dot") is None:
                raise UserError(f"writing {suffix} needs Graphviz's 'dot' program (apt install graphviz); "
                                f"write a .dot file instead")
            graph.write(str(path), format=suffix[1:])  # what pydot's write_png/write_svg do
    except OSError as exc:
        raise UserError(f"cannot write {path}: {exc.strerror or exc}") from None
    print(f"wrote {path}")
    return 0
