"""pi0.5 (or any openpi policy) served by openpi's `serve_policy`, over its websocket protocol.

The protocol, as openpi's `WebsocketPolicyServer` speaks it: on connect the server sends one
binary frame with its metadata (msgpack); then each binary request frame (a msgpack observation)
gets one binary reply (the msgpack result with "actions"), or a text frame carrying the server's
error (traceback), after which the server closes the connection. Arrays use openpi's numpy
encoding (`mmhri.policy.codec`). Authentication: `Authorization: Api-Key <key>`.

Only the ALOHA observation keys go out (state, images, prompt): pi0.5 knows nothing of ours.
The prompt is kept inside pi0.5's token budget (`fit_prompt`).
"""

from __future__ import annotations

import re

import numpy as np
import websockets.sync.client

from mmhri.errors import MmhriError
from mmhri.policy import codec
from mmhri.policy.protocol import IMAGE_KEYS

PI05_MAX_TOKENS = 200  # pi0.5's max_token_len (prompt + the discretised state it appends)
STATE_TOKENS = 14 + 16  # the state, one token a joint, plus its "State: ...; Action:" framing
CHARS_PER_TOKEN = 3.0  # conservative for PaliGemma's SentencePiece on English (about 4 in practice)


def fit_prompt(text: str, max_tokens: int = PI05_MAX_TOKENS - STATE_TOKENS) -> str:
    """Shorten `text` at a sentence, then a word, boundary so it fits `max_tokens` (estimated).

    The estimate (characters / 3) over-counts PaliGemma's tokens for English, so a fitted prompt
    is never cut by the tokenizer; the exact count needs the tokenizer, which mmHRI does not ship.
    """
    limit = int(max_tokens * CHARS_PER_TOKEN)
    text = " ".join(text.split())
    if len(text) <= limit:
        return text
    sentences = re.split(r"(?<=[.!?])\s+", text)
    out = ""
    for s in sentences:
        if len(out) + len(s) + 1 > limit:
            break
        out = f"{out} {s}".strip()
    return out or text[:limit].rsplit(" ", 1)[0]


class OpenpiPolicyError(MmhriError):
    pass


class RemoteOpenpiPolicy:
    """A client of an openpi policy server (pi0.5 `serve_policy`, or `mmhri serve`)."""

    def __init__(self, uri: str, api_key: str | None = None, open_timeout_s: float = 10.0):
        self.uri = uri if uri.startswith("ws") else f"ws://{uri}"
        headers = {"Authorization": f"Api-Key {api_key}"} if api_key else None
        try:
            self._ws = websockets.sync.client.connect(
                self.uri,
                compression=None,
                max_size=None,
                additional_headers=headers,
                open_timeout=open_timeout_s,
                legacy=True,
            )
        except (OSError, TimeoutError, websockets.exceptions.InvalidHandshake) as e:
            raise OpenpiPolicyError(f"cannot connect to the openpi policy server at {self.uri}: {e}") from None
        first = self._ws.recv()
        if not isinstance(first, bytes):
            raise OpenpiPolicyError(
                f"{self.uri}: the server's first message is text, not msgpack metadata: {first[:200]}"
            )
        self.metadata = codec.unpackb(first)

    @staticmethod
    def aloha_observation(obs: dict) -> dict:
        out = {"state": np.asarray(obs["state"], np.float32), "images": {k: obs["images"][k] for k in IMAGE_KEYS}}
        if "prompt" in obs:
            out["prompt"] = fit_prompt(obs["prompt"])
        return out

    def infer(self, obs: dict) -> dict:
        try:
            self._ws.send(codec.packb(self.aloha_observation(obs)))
            reply = self._ws.recv()
        except websockets.exceptions.ConnectionClosed as e:
            raise OpenpiPolicyError(f"the openpi policy server at {self.uri} closed the connection ({e})") from None
        if isinstance(reply, str):
            last = reply.strip().splitlines()[-1] if reply.strip() else "unknown error"
            raise OpenpiPolicyError(f"the openpi policy server reported an error: {last}")
        return codec.unpackb(reply)

    def reset(self) -> None:
        pass

    def close(self) -> None:
        self._ws.close()
