"""The loop identity (shared/src/transport/identity.rs LoopIdentity): the
structure both ends must share (model, coordinates, sizes, h) and the model's
parameters with their FNV-1a hash, which a controller may accept differing."""

from __future__ import annotations

import decimal
import math
import struct
from dataclasses import dataclass

PARAMETERS_KEY = "model-parameters"
HASH_KEY = "model-hash"
ALLOW_KEY = "creator-allows-model-mismatch"
ATTRIBUTE_VALUE_BYTES = 256  # iceoryx2's longest attribute value
TRUNCATED = "(more)"


def rust_display(x: float) -> str:
    """f64 as Rust's `{}` prints it: the shortest string that reads back, never an exponent."""
    if math.isnan(x):
        return "NaN"
    if math.isinf(x):
        return "inf" if x > 0 else "-inf"
    text = repr(float(x))
    if "e" in text or "E" in text:
        text = format(decimal.Decimal(text), "f")
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    return text


def parameter_hash(parameters: list[tuple[str, float]]) -> str:
    """ModelSpec::parameter_hash: 64-bit FNV-1a over each key and its value's bits (little endian)."""
    h = 0xCBF29CE484222325
    for key, value in parameters:
        for byte in key.encode() + struct.pack("<d", value):
            h ^= byte
            h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return f"{h:016x}"


def parameter_string(parameters: list[tuple[str, float]]) -> str:
    """`model.KEY=VALUE;...`, cut after the last whole entry that fits an attribute value."""
    out = ""
    for key, value in parameters:
        entry = f"{';' if out else ''}model.{key}={rust_display(value)}"
        if len(out) + len(entry) + len(TRUNCATED) + 1 > ATTRIBUTE_VALUE_BYTES:
            return out + ";" + TRUNCATED
        out += entry
    return out


def _pairs(text: str) -> list[tuple[str, str]]:
    return [tuple(kv.split("=", 1)) for kv in text.split(";") if "=" in kv]


@dataclass
class Identity:
    """What this plant announces: `entries` must match the peer's, `parameters` may differ."""

    entries: list[tuple[str, str]]
    parameters: str  # the `model-parameters` attribute value
    hash: str  # the `model-hash` attribute value

    @classmethod
    def of_parameters(cls, entries: list[tuple[str, str]], parameters: list[tuple[str, float]]) -> Identity:
        return cls(entries, parameter_string(parameters), parameter_hash(parameters))

    @classmethod
    def of_attributes(cls, attributes: list[tuple[str, str]]) -> Identity:
        """From the attributes `ctc plant-description` lists (as the Rust plant announces them)."""
        extra = (PARAMETERS_KEY, HASH_KEY, ALLOW_KEY)
        found = dict(attributes)
        for key in (PARAMETERS_KEY, HASH_KEY):
            if key not in found:
                raise ValueError(f"the identity has no `{key}` attribute")
        entries = [(k, v) for k, v in attributes if k not in extra]
        return cls(entries, found[PARAMETERS_KEY], found[HASH_KEY])

    def attributes(self) -> list[tuple[str, str]]:
        """The attributes a plant writes when it creates the loop's services."""
        # Only a controller may accept another model; a plant never says so.
        return self.entries + [(PARAMETERS_KEY, self.parameters), (HASH_KEY, self.hash), (ALLOW_KEY, "false")]

    def differences(self, theirs: str, their_hash: str | None) -> list[str]:
        """LoopIdentity::differences: each parameter that differs, or the hash when only it does."""
        mine, other = _pairs(self.parameters), _pairs(theirs)
        # A list cut to fit one attribute value is compared on what it lists;
        # the hash tells whether the rest differ.
        theirs_cut, mine_cut = theirs.endswith(TRUNCATED), self.parameters.endswith(TRUNCATED)
        out = []
        for key, value in mine:
            found = [v for k, v in other if k == key]
            if not found:
                if not theirs_cut:
                    out.append(f"{key} is absent there, {value} here")
            elif found[0] != value:
                out.append(f"{key} is {found[0]} there, {value} here")
        if not out and their_hash is not None and their_hash != self.hash:
            out.append(f"parameters beyond the listed ones differ (model-hash {their_hash} there, {self.hash} here)")
        for key, value in other:
            if not mine_cut and not any(k == key for k, _ in mine):
                out.append(f"{key} is {value} there, absent here")
        return out

    def toml(self) -> str:
        lines = [f'{key} = "{value}"' for key, value in self.entries]
        lines.append(f'{PARAMETERS_KEY} = "{self.parameters}"')
        lines.append(f'{HASH_KEY} = "{self.hash}"')
        return "\n".join(lines) + "\n"
