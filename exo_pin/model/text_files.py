"""Reading parameters files and URDFs: UTF-8 only, bounded size, YAML without aliases.

A file that is not UTF-8 text, is larger than any parameters file or URDF could be, or is a YAML
document using anchors and aliases (``&a`` / ``*a``: the "billion laughs" of YAML, where a 392 B
file expands to gigabytes) is refused with one clear line, before anything is parsed.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from exo_pin.exceptions import ExoPinError

#: Largest parameters file read [bytes] (a real one is under 2 kB).
PARAMETERS_MAX_BYTES = 1 << 20
#: Largest URDF read [bytes] (the generated one is about 3 kB; meshes are separate files).
URDF_MAX_BYTES = 16 << 20


def read_text(path: Path, error: type[ExoPinError], what: str, max_bytes: int) -> str:
    """The UTF-8 text of ``path`` (a leading byte-order mark is dropped).

    Args:
        path: The file.
        error: Exception class raised on failure (``ParameterError``, ``ModelError``).
        what: What the file is, for the message (``"parameters file"``, ``"URDF"``).
        max_bytes: Largest size accepted [bytes].

    Raises:
        error: the file is larger than ``max_bytes`` or not UTF-8 text (naming the first bad
            byte and its offset).
    """
    size = path.stat().st_size
    if size > max_bytes:
        raise error(f"{what} {str(path)!r} has {size} bytes; at most {max_bytes} are accepted")
    data = path.read_bytes()
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise error(
            f"{what} {str(path)!r} is not UTF-8 text: byte 0x{data[exc.start]:02x} at offset "
            f"{exc.start}; save it as UTF-8 (e.g. iconv -f latin1 -t utf-8)"
        ) from None


class _NoAliasLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses anchors and aliases (no expansion, so no alias bomb)."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.YAMLError(
                f"alias *{event.anchor} at line {event.start_mark.line + 1}: anchors and aliases "
                "are not accepted in a parameters file (write each value out)"
            )
        return super().compose_node(parent, index)


def load_yaml(text: str) -> Any:
    """Parse YAML with the safe loader, refusing aliases (:class:`yaml.YAMLError` otherwise)."""
    return yaml.load(text, Loader=_NoAliasLoader)  # noqa: S506 (a SafeLoader subclass)
