"""The live view of ``hemob simulate --live`` (docs/reference/commands.md, live view): Foxglove's SDK
WebSocket server (``foxglove.start_server``) on a context in which the run log
(hemob_mj.io.log.McapLog) opens a copy of each of its channels, so that every message of run.mcap
is streamed as it is logged, paced to ``rate`` times real time. A message logged once (the
scene) is latched: a viewer that subscribes later gets it too, LATCH_WAIT after it subscribes.

The server starts once every channel of the run is in its context (McapLog makes them all,
then calls :meth:`LiveView.start`): for a channel made while a viewer is connected, the SDK's
server can take the viewer's subscription before it has recorded the channel as advertised to
it (foxglove-sdk 0.30, about one early viewer in five), answer "Unknown channel ID", and never
stream that channel to it."""
from __future__ import annotations

import errno
import socket
import threading
import time

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765
LATCH_WAIT = 0.05     # s, from a subscription to the sending again of the latched messages


class LiveError(ValueError):
    """The live view's server cannot start (the CLI: exit 2 naming the option)."""


class LiveView:
    """A WebSocket server for one run. ``rate``: simulated seconds per real second (0: as fast
    as the run goes). Use as a context manager, or call :meth:`start` and :meth:`stop`;
    :class:`hemob_mj.io.log.McapLog` (``live=``) logs through :attr:`context` and calls
    :meth:`pace` before each message."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, rate: float = 1.0,
                 name: str = "hemob", on_start=None):
        if not rate >= 0.0:
            raise LiveError(f"--rate: {rate} is outside the accepted range [0, inf)")
        self.host, self.port, self.rate, self.name = host, int(port), float(rate), name
        self.on_start = on_start  # called with the view once it serves (its port known)
        self.context = None
        self.server = None
        self._channels = {}       # topic → the channel of this view's context
        self._origin = None       # the real time at which simulated time 0 is due
        self._latched = {}        # topic → (channel, messages, log time) sent to late subscribers
        self._due = {}            # topic → the timer of its latched messages' next sending
        self._lock = threading.Lock()

    def _context(self):
        if self.context is None:
            import foxglove
            self.context = foxglove.Context()
        return self.context

    def channel(self, topic: str, schema_name: str, schema: bytes):
        """The view's JSON channel of ``topic`` (made on first call) with the JSON Schema
        ``schema`` (its text). Make every channel before :meth:`start` (see the module's
        note); one made later is advertised to the viewers connected then."""
        ch = self._channels.get(topic)
        if ch is None:
            from foxglove import Channel, Schema
            ch = self._channels[topic] = Channel(
                topic, schema=Schema(name=schema_name, encoding="jsonschema", data=schema),
                message_encoding="json", context=self._context())
        return ch

    def check(self) -> None:
        """:class:`LiveError` naming ``--port`` where the address is in use, ``--host`` where it
        cannot be bound, checked before anything runs by a probe that binds as the server does
        (SO_REUSEADDR); :meth:`start` raises the same should the port be taken meanwhile."""
        if self.server is not None:
            return
        try:
            family, kind, proto, _, addr = socket.getaddrinfo(self.host, self.port,
                                                              type=socket.SOCK_STREAM)[0]
            with socket.socket(family, kind, proto) as s:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
                s.bind(addr)
        except OSError as e:
            field = "--port" if e.errno == errno.EADDRINUSE else "--host"
            raise LiveError(f"{field}: cannot serve the live view on {self.host}:{self.port}: "
                            f"{e.strerror or e}") from None

    def start(self) -> LiveView:
        """Bind and serve (once) the channels made so far; :class:`LiveError` as :meth:`check`."""
        if self.server is not None:
            return self
        import foxglove
        from foxglove.websocket import ServerListener

        view = self

        class Listener(ServerListener):
            def on_subscribe(self, client, channel) -> None:
                view._subscribed(channel.topic)

        try:
            self.server = foxglove.start_server(name=self.name, host=self.host, port=self.port,
                                                context=self._context(), server_listener=Listener())
        except RuntimeError as e:
            why = str(e).split(": ", 1)[-1]
            field = "--port" if "in use" in why.lower() else "--host"
            raise LiveError(f"{field}: cannot serve the live view on {self.host}:{self.port}: {why}") \
                from None
        self.port = self.server.port
        if self.on_start is not None:
            self.on_start(self)
        return self

    def latch(self, channel, message, log_time: int) -> None:
        """``message`` (its bytes, or a list of messages' bytes, on ``channel`` of :attr:`context`)
        is sent again whenever a client subscribes from now on (:meth:`_subscribed`). It goes
        to every subscriber then: the SDK sends to one client only by a sink id, which the
        clients its Python listener is given do not carry."""
        msgs = [message] if isinstance(message, (bytes, bytearray, str)) else list(message)
        self._latched[channel.topic()] = (channel, msgs, log_time)

    def _subscribed(self, topic: str) -> None:
        """A client subscribed to ``topic`` (the server's thread): its latched messages go again
        to every subscriber LATCH_WAIT later, once for all that subscribe meanwhile (else a
        burst of viewers would each trigger a copy to all)."""
        with self._lock:
            if topic not in self._latched or topic in self._due:
                return
            timer = self._due[topic] = threading.Timer(LATCH_WAIT, self._resend, (topic,))
        timer.daemon = True
        timer.start()

    def _resend(self, topic: str) -> None:
        with self._lock:
            self._due.pop(topic, None)        # one subscribing from now on is sent it again
            channel, msgs, log_time = self._latched[topic]
        if self.server is not None:
            for msg in msgs:
                channel.log(msg, log_time=log_time)

    def pace(self, t: float) -> None:
        """Wait until simulated time ``t`` is due (the first message sets the clock; a run
        behind it is not made to catch up by skipping)."""
        if self.rate <= 0.0:
            return
        now = time.perf_counter()
        if self._origin is None:
            self._origin = now - t / self.rate
        due = self._origin + t / self.rate
        if due > now:
            time.sleep(due - now)
        elif now - due > 1.0:          # more than a second behind: no burst to catch up
            self._origin = now - t / self.rate

    def stop(self) -> None:
        with self._lock:
            for timer in self._due.values():
                timer.cancel()
            self._due.clear()
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
