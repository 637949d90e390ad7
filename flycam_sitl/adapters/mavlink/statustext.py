"""STATUSTEXT in chunks (MAVLink 2's ``id`` / ``chunk_seq``): the one place a vehicle builds them, and the reassembly
our own clients (the agent's link, the test kit's ground station) apply to what they receive.

A text of at most 50 characters is one message with id 0 ("the only chunk"). A longer one gets the next id of the
sender (1 ... 65535, never 0) and goes out as chunks of 50 characters with chunk_seq 0, 1, ...; the last chunk is
shorter (NUL-padded), and a text whose length is a multiple of 50 is closed by an empty chunk, so that a receiver
always sees where it ends (ArduPilot's scheme; PX4 numbers every text, single ones too, and sends no closing chunk:
docs/mavlink.md "STATUSTEXT"). Texts are cut at PX4's 126 characters (its mavlink_log text of 127 bytes).
"""

from __future__ import annotations

from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mavlink

CHUNK = 50  # STATUSTEXT.text is char[50]
MAX_TEXT = 126  # PX4's mavlink_log text: char[127] with its NUL
_MAX_PENDING = 8  # texts being reassembled at once; older ones are dropped (lost chunks)


@dataclass
class StatustextSender:
    """The chunk ids of one vehicle."""

    last_id: int = 0

    def build(self, severity: int, text: str) -> list[mavlink.MAVLink_statustext_message]:
        """The STATUSTEXT messages that carry ``text`` (non-ASCII characters become '?')."""
        raw = text.encode("ascii", "replace")[:MAX_TEXT]
        if len(raw) <= CHUNK:
            return [mavlink.MAVLink_statustext_message(severity, raw, 0, 0)]
        self.last_id = self.last_id % 0xFFFF + 1
        pieces = [raw[i:i + CHUNK] for i in range(0, len(raw), CHUNK)]
        if len(pieces[-1]) == CHUNK:
            pieces.append(b"")
        return [mavlink.MAVLink_statustext_message(severity, p, self.last_id, seq) for seq, p in enumerate(pieces)]


@dataclass
class StatustextAssembler:
    """Whole texts from the STATUSTEXT messages of one sender (as MAVSDK and MAVProxy reassemble them): id 0 is a
    whole text; chunks of one id are joined in chunk_seq order until one shorter than 50 characters, a gap marked
    " ... "."""

    pending: dict[int, dict[int, str]] = field(default_factory=dict)

    def add(self, msg: mavlink.MAVLink_statustext_message) -> str | None:
        """The completed text, or None while a chunked one is still open."""
        text = str(msg.text).split("\x00", 1)[0]
        text_id, seq = int(getattr(msg, "id", 0) or 0), int(getattr(msg, "chunk_seq", 0) or 0)
        if text_id == 0:
            return text
        chunks = self.pending.setdefault(text_id, {})
        chunks[seq] = text
        while len(self.pending) > _MAX_PENDING:
            del self.pending[next(iter(self.pending))]
        if len(text) >= CHUNK:
            return None
        del self.pending[text_id]
        out, expected = "", 0
        for k in sorted(chunks):
            if k > seq:
                break
            out += (" ... " if k != expected else "") + chunks[k]
            expected = k + 1
        return out
