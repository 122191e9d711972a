"""A :class:`fleet.bus.Bus` over an open Zenoh session, with the fleet's Zenoh metadata.

Every sample says what it is and where it comes from (docs/design.md, "Zenoh metadata"): its
encoding is ``application/msgpack`` with the schema name of its key's message type
(:func:`encoding_for`), and its source info is its publisher's id with a sequence number of its
own, so a subscriber sees the Zenoh id of the session that published it.
"""

from __future__ import annotations

import itertools
import threading

import zenoh

from fleet.bus import Answer, Callback
from fleet.protocol import parse_key, schema_name

# Zenoh 1.10 predefines no msgpack encoding, so it travels as its string.
MSGPACK = zenoh.Encoding("application/msgpack")
SOURCE_SN_MASK = 0xFFFF_FFFF  # a source sequence number is a u32: it wraps


def encoding_for(key: str) -> zenoh.Encoding:
    """``application/msgpack;fleet.<Type>`` on a key of the key space (``protocol.schema_name`` of
    its message type), plain ``application/msgpack`` on any other key."""
    info = parse_key(key)
    return MSGPACK if info is None else MSGPACK.with_schema(schema_name(info.msg_type))


class _Publisher:
    """A declared publisher whose every put carries its source info: its id and the next number."""

    def __init__(self, publisher: zenoh.Publisher) -> None:
        self.publisher = publisher
        self._id = publisher.id
        self._sn = itertools.count()  # next() is atomic: the world puts events from two threads

    def put(self, payload: bytes) -> None:
        source = zenoh.SourceInfo(self._id, next(self._sn) & SOURCE_SN_MASK)
        self.publisher.put(payload, source_info=source)


def is_express(key: str) -> bool:
    """Whether a put on ``key`` is sent at once (Zenoh's express) or batched with the next express
    message of its link: the key's ``Channel.delivery``; express off the key space."""
    info = parse_key(key)
    return info is None or info.channel.delivery == "express"


class ZenohBus:
    """Publishers are declared once per key, reliable and blocking (nothing is dropped), with the
    key's encoding, delivery (:func:`is_express`) and their source info; a queryable answers with
    the key's encoding too.

    Closing races the callbacks of samples still arriving: once :meth:`close` has begun, a sample
    is not handed to its callback and a put does nothing, quietly; a put and the undeclaring of
    the publishers exclude each other (a publisher undeclared while it puts raised in Zenoh)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self.zid = str(session.zid())
        self._pubs: dict[str, _Publisher] = {}
        self._putting = threading.RLock()  # reentrant: a local subscriber's callback may put inside a put
        self._closed = False
        self._subs: list[zenoh.Subscriber] = []
        self._queryables: list[zenoh.Queryable] = []

    def put(self, key: str, payload: bytes) -> None:
        with self._putting:
            if self._closed:
                return
            pub = self._pubs.get(key)
            if pub is None:
                pub = self._pubs[key] = _Publisher(self.session.declare_publisher(
                    key, encoding=encoding_for(key), reliability=zenoh.Reliability.RELIABLE,
                    congestion_control=zenoh.CongestionControl.BLOCK,
                    express=is_express(key)))  # lockstep is request-reply: batched only what rides along
            pub.put(payload)

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            if not self._closed:
                info = sample.source_info
                callback(str(sample.key_expr), sample.payload.to_bytes(),
                         None if info is None else str(info.source_id.zid))

        origin = zenoh.Locality.REMOTE if remote else zenoh.Locality.ANY
        self._subs.append(self.session.declare_subscriber(key_expr, on_sample, allowed_origin=origin))

    def serve(self, key: str, answer: Answer) -> None:
        """Answer every query that matches ``key``, whatever its parameters or payload (ignored),
        on the queryable's own thread; an answer that raises is an error reply, never a raise."""
        encoding = encoding_for(key)

        def on_query(query: zenoh.Query) -> None:
            try:
                with query:  # dropped when done, so that the querier's get ends
                    try:
                        payload = answer()
                    except Exception as exc:  # a callback never raises
                        query.reply_err(f"{key}: {type(exc).__name__}")
                        return
                    query.reply(key, payload, encoding=encoding)
            except Exception:  # the querier went away, or the session is closing: nothing to tell
                pass

        self._queryables.append(self.session.declare_queryable(key, on_query))

    def query(self, key_expr: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]:
        """Every answer to ``key_expr`` within ``timeout_s``, as (key, payload), in arrival order."""
        return [(str(r.ok.key_expr), r.ok.payload.to_bytes())
                for r in self.session.get(key_expr, timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)
                if r.ok is not None]

    def close(self) -> None:
        with self._putting:
            self._closed = True
        for q in self._queryables:  # not under the lock: a callback in progress may be waiting for it
            q.undeclare()
        for s in self._subs:
            s.undeclare()
        self._queryables.clear()
        self._subs.clear()
        with self._putting:
            for p in self._pubs.values():
                p.publisher.undeclare()
            self._pubs.clear()

    def __enter__(self) -> "ZenohBus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
