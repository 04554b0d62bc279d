"""Text for viser's GUI: what users named (robots, campaigns, poses, messages) is shown, never run.

viser's markdown element renders raw HTML unsanitised (its client runs react-markdown with
`rehypeRawDom`), so a robot named `<iframe srcdoc="<script>…">` in a markdown panel would run
in every tab that shows it. Its other elements (dropdown options, labels, hints) are React
text nodes. Every string the viewer hands to viser's GUI goes through one of two functions:

- `to_markdown(value)` for markdown elements: a `Markdown` (this code's own markdown, with
  whatever is formatted into it escaped by `Markdown.format`) passes as written; any other
  value is escaped whole, so it reads as typed: `&<>"'` become character references, every
  other ASCII punctuation character is backslash-escaped (CommonMark allows that for all of
  them), so no tag, link, image, emphasis or table can form.
- `to_plain(value)` for text elements: `<` `>` become `‹` `›`, so that no markup survives
  even where a future client would render it.

Both turn control characters (newlines, NUL, bidirectional overrides) into spaces: one line,
read in the order typed. `SafeGui` wraps viser's GUI API so that the viewer's markdown panels
and dropdowns always go through them (`.content`, `.options` and `.value` writes included).
"""

from __future__ import annotations

import re
import string
from collections.abc import Iterable
from typing import Any, Generic, TypeVar

from viser import GuiApi, GuiDropdownHandle, GuiMarkdownHandle

__all__ = ["Markdown", "SafeGui", "to_markdown", "to_plain"]

_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029\u202a-\u202e\u2066-\u2069]")
_MARKDOWN_ESCAPES = {c: "\\" + c for c in string.punctuation} | {
    "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}
_MARKDOWN_TABLE = str.maketrans(_MARKDOWN_ESCAPES)
_PLAIN_TABLE = str.maketrans({"<": "‹", ">": "›"})


class Markdown(str):
    """Markdown written by this code (trusted): `to_markdown` passes it as it is."""

    __slots__ = ()

    def format(self, *args: Any, **kwargs: Any) -> Markdown:
        """`str.format` with every value escaped (`Markdown` values and numbers as they are)."""
        return Markdown(_FORMATTER.vformat(self, args, kwargs))


class _EscapingFormatter(string.Formatter):
    def format_field(self, value: Any, format_spec: str) -> str:
        text = format(value, format_spec)
        if isinstance(value, Markdown) or (isinstance(value, (int, float)) and not isinstance(value, bool)):
            return text
        return to_markdown(text)


_FORMATTER = _EscapingFormatter()


def to_markdown(value: object) -> str:
    """Markdown for a viser markdown element that shows `value` as text (a `Markdown` as written)."""
    if isinstance(value, Markdown):
        return str(value)
    return _CONTROL.sub(" ", str(value)).translate(_MARKDOWN_TABLE)


def to_plain(value: object) -> str:
    """`value` for a viser text element (dropdown option, label): one line, no `<` `>`."""
    return _CONTROL.sub(" ", str(value)).translate(_PLAIN_TABLE)


H = TypeVar("H")


class _Handle(Generic[H]):
    """A viser GUI handle whose text properties go through this module; the rest passes through."""

    __slots__ = ("handle",)
    handle: H

    def __init__(self, handle: H) -> None:
        object.__setattr__(self, "handle", handle)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.handle, name)

    def __setattr__(self, name: str, value: Any) -> None:
        if isinstance(getattr(type(self), name, None), property):
            object.__setattr__(self, name, value)
        else:
            setattr(self.handle, name, value)


class MarkdownPanel(_Handle[GuiMarkdownHandle]):
    """viser's markdown handle: `.content` is always `to_markdown` of what it is given."""

    __slots__ = ()

    @property
    def content(self) -> str:
        return self.handle.content

    @content.setter
    def content(self, value: object) -> None:
        self.handle.content = to_markdown(value)


class Dropdown(_Handle[GuiDropdownHandle[str]]):
    """viser's dropdown handle: `.options` and `.value` are always `to_plain` of what they are given."""

    __slots__ = ()

    @property
    def options(self) -> tuple[str, ...]:
        return self.handle.options

    @options.setter
    def options(self, values: Iterable[object]) -> None:
        self.handle.options = [to_plain(v) for v in values]

    @property
    def value(self) -> str:
        return self.handle.value

    @value.setter
    def value(self, value: object) -> None:
        self.handle.value = to_plain(value)  # type: ignore[misc]  # viser's `value` has a setter that mypy does not see


class SafeGui:
    """viser's `GuiApi` for the viewer: markdown and dropdowns through `to_markdown` / `to_plain`.

    Other elements (folders, buttons, sliders, checkboxes) pass through: their labels and hints
    are the viewer's own constants.
    """

    def __init__(self, gui: GuiApi) -> None:
        self._gui = gui

    def add_markdown(self, content: object, **kwargs: Any) -> MarkdownPanel:
        return MarkdownPanel(self._gui.add_markdown(to_markdown(content), **kwargs))

    def add_dropdown(self, label: str, options: Iterable[object], *, initial_value: object = None,
                     hint: str | None = None, **kwargs: Any) -> Dropdown:
        return Dropdown(self._gui.add_dropdown(
            to_plain(label), [to_plain(o) for o in options],
            initial_value=None if initial_value is None else to_plain(initial_value),
            hint=None if hint is None else to_plain(hint), **kwargs))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._gui, name)
