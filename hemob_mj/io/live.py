"""The live view of ``hemob simulate --live`` (docs/reference/commands.md, live view): Foxglove's SDK
WebSocket server (``foxglove.start_server``) on a context in which the run log
(hemob_mj.io.log.McapLog) opens a twin of each of its channels, so that every channel of run.mcap
is advertised to the Foxglove app and every message is streamed as it is logged, paced to
``rate`` times real time. A message logged once (the scene) is latched: a viewer that
subscribes later gets it too."""
from __future__ import annotations

import time

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


class LiveError(ValueError):
    """The live view's server cannot start (the CLI: exit 2 naming the option)."""


class LiveView:
    """A WebSocket server for one run. ``rate``: simulated seconds per real second (0: as fast
    as the run goes). Use as a context manager, or call :meth:`start` and :meth:`stop`;
    :class:`hemob_mj.io.log.McapLog` (``live=``) logs through :attr:`context` and calls
    :meth:`pace` before each message."""

    def __init__(self, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT, rate: float = 1.0,
                 name: str = "hemob"):
        if not rate >= 0.0:
            raise LiveError(f"--rate: {rate} is outside the accepted range [0, inf)")
        self.host, self.port, self.rate, self.name = host, int(port), float(rate), name
        self.context = None
        self.server = None
        self._origin = None       # the real time at which simulated time 0 is due
        self._latched = {}        # topic → (channel, message, log time) sent to late subscribers

    def start(self) -> LiveView:
        """Bind and serve (once). Raises :class:`LiveError` naming ``--port`` where the
        address is in use, ``--host`` where it cannot be bound at all."""
        if self.server is not None:
            return self
        import foxglove
        from foxglove.websocket import ServerListener

        view = self

        class Listener(ServerListener):
            def on_subscribe(self, client, channel) -> None:
                held = view._latched.get(channel.topic)
                if held is not None:
                    held[0].log(held[1], log_time=held[2])

        self.context = foxglove.Context()
        try:
            self.server = foxglove.start_server(name=self.name, host=self.host, port=self.port,
                                                context=self.context, server_listener=Listener())
        except RuntimeError as e:
            why = str(e).split(": ", 1)[-1]
            field = "--port" if "in use" in why.lower() else "--host"
            raise LiveError(f"{field}: cannot serve the live view on {self.host}:{self.port}: {why}") \
                from None
        self.port = self.server.port
        return self

    def latch(self, channel, message, log_time: int) -> None:
        """``message`` (its bytes, on ``channel``, one of
        :attr:`context`'s) is sent again to each client that subscribes to it from now on."""
        self._latched[channel.topic()] = (channel, message, log_time)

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
        if self.server is not None:
            self.server.stop()
            self.server = None

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
