"""Composing campaign YAML with a bound on what aliases expand to.

YAML aliases (``&a`` ... ``*a``) make a document a graph: nine levels of nine aliases each
compose in microseconds but stand for 9**9 (387 million) nodes, and every walk of the tree
(our line marks, ``yaml.safe_load``'s data, pydantic) visits all of them, so a 200-byte file
ran 27 s into MemoryError. ``x: &a [*a]`` is a node inside itself: every walk recurses until
RecursionError. PyYAML's SafeLoader refuses neither, so the composer here measures while it
composes: each node's *expanded* size (itself plus its children, an alias counting as the
whole node it names) is summed bottom-up in time linear in the text, and a document over
``MAX_EXPANDED_NODES`` or an alias to a node still being composed (a recursive alias) is
refused with the line of the offending node. A campaign file has a few hundred nodes; a long
grid a few thousand; the bound leaves a hundredfold room above that. Nesting is bounded too
(``[[[[...]]]]`` thousands deep ran the recursive composer into RecursionError).
"""

from __future__ import annotations

from typing import Any

import yaml
from yaml.composer import ComposerError

MAX_EXPANDED_NODES = 100_000
# Nesting deeper than this is refused: PyYAML's composer recurses once per level and would end
# in RecursionError near 1,000 (a campaign file nests about 5 deep).
MAX_DEPTH = 100


class BoundedSafeLoader(yaml.SafeLoader):
    """SafeLoader whose composer refuses alias bombs and recursive aliases."""

    def __init__(self, stream: Any) -> None:
        super().__init__(stream)
        self._expanded: dict[int, int] = {}  # id(node) -> its expanded size, once composed
        self._depth = 0

    def compose_node(self, parent: yaml.Node | None, index: Any) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            target = self.anchors.get(event.anchor)
            if target is not None and id(target) not in self._expanded:
                # The anchor's node is an ancestor of this alias: it would contain itself.
                raise ComposerError(
                    None,
                    None,
                    f"the alias *{event.anchor} refers to a node that contains it "
                    "(a recursive alias)",
                    event.start_mark,
                )
            return super().compose_node(parent, index)
        if self._depth >= MAX_DEPTH:
            raise ComposerError(
                None,
                None,
                f"nested more than {MAX_DEPTH} levels deep (a campaign file needs about 5)",
                self.peek_event().start_mark,
            )
        self._depth += 1
        try:
            node = super().compose_node(parent, index)
        finally:
            self._depth -= 1
        # PyYAML composes a node for every event here; only its stub says "or None".
        assert node is not None
        size = 1 + sum(self._expanded[id(child)] for child in _children(node))
        if size > MAX_EXPANDED_NODES:
            raise ComposerError(
                None,
                None,
                f"this node expands to {size:,} nodes through its aliases, more than the "
                f"{MAX_EXPANDED_NODES:,} a campaign file may hold (an alias bomb?)",
                node.start_mark,
            )
        self._expanded[id(node)] = size
        return node


def _children(node: yaml.Node) -> list[yaml.Node]:
    if isinstance(node, yaml.MappingNode):
        return [part for pair in node.value for part in pair]
    if isinstance(node, yaml.SequenceNode):
        return list(node.value)
    return []


def compose(text: str) -> yaml.Node | None:
    """``yaml.compose`` with the bounds above (raises yaml.MarkedYAMLError like it)."""
    return yaml.compose(text, Loader=BoundedSafeLoader)
