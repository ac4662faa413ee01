"""The study's screens in the console: the participant's page (static/study.html, study.js) and its
websocket, mounted on the console's server (docs/study.md, "The live participant").

The page shows one screen at a time, as the study's runner (jobs/study_live.py) sets it: the form,
the training's countdown, "ready" (the participant starts the task), the task (its clock, the time
left, the reset and give-up buttons), the difficulty score, the survey, done. Below it, the console
page itself (cameras, IR bars, forces, keys) in a frame. Messages are JSON text, both ways:

- server to page: ``{"type": "screen", "screen": NAME, ...}`` (what to show), ``{"type": "accepted",
  "what": KIND}``, ``{"type": "refused", "reason": ..., "rejected": N}``, and during a task ``{"type":
  "clock", "elapsed_s": T, "left_s": L}`` (the task's simulated time and what is left of its limit);
- page to server: ``{"type": "form", "experience": E, "hours": H or null}``, ``{"type": "start"}``,
  ``{"type": "give_up"}``, ``{"type": "reset"}``, ``{"type": "score", "index": I, "value": V}``,
  ``{"type": "survey", "answers": {question: V}}``.

The page's input is untrusted: :func:`parse_study_message` refuses, by name, a message over
:data:`MAX_STUDY_MESSAGE_BYTES`, a field the message does not have (a name field above all: no
names are stored), a string over :data:`MAX_STRING_CHARS`, a score off the protocol's scale, an
unknown survey question or a missing answer; :class:`StudyChannel` answers each refusal and counts it.
The page checks the same bounds for the person's sake, but only these checks count.
"""

from __future__ import annotations

import asyncio
import hmac
import json
import math
import queue
import threading
from importlib import resources

from aiohttp import WSMsgType, web

from drake_baxter.console.messages import ConsoleInputError

__all__ = [
    "MAX_STRING_CHARS",
    "MAX_STUDY_MESSAGE_BYTES",
    "RESET_KEY",
    "START_KEY",
    "STUDY_FIELDS",
    "StudyChannel",
    "StudyInputError",
    "parse_study_message",
]

#: A survey of a few dozen questions fits; anything longer is refused unread [characters].
MAX_STUDY_MESSAGE_BYTES = 4096
#: The longest string a study message may hold (an experience, a question's name) [characters].
MAX_STRING_CHARS = 64
#: The key that starts the training and each task (the console acts on no Enter). Giving up is the
#: console's Stop key (Escape) or the page's button.
START_KEY = "Enter"
#: The key that restarts the running task's scene (the experimenter's reset after a failure, as thesis 6.2
#: restarted its last test; counted as a failure), as the page's Reset button does. The console acts on no
#: Backspace.
RESET_KEY = "Backspace"
#: Each message type's fields besides "type".
STUDY_FIELDS = {
    "form": ("experience", "hours"),
    "start": (),
    "give_up": (),
    "reset": (),
    "score": ("index", "value"),
    "survey": ("answers",),
}
#: The most hours a form may claim (a working life at the system) [h].
MAX_HOURS = 1e5


class StudyInputError(ConsoleInputError):
    """A study message from the page that the study refuses (answered with ``refused``, counted)."""


def _whole(value, low: int, high: int, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or not (low <= value <= high):
        raise StudyInputError(f"{what} {str(value)[:MAX_STRING_CHARS]!r}: must be a whole number from {low} to {high}")
    return value


def _short_strings(value, where: str) -> None:
    """Refuses any string (key or value, at any depth) over MAX_STRING_CHARS."""
    if isinstance(value, str) and len(value) > MAX_STRING_CHARS:
        raise StudyInputError(f"{where}: a string of {len(value)} characters; at most {MAX_STRING_CHARS}")
    if isinstance(value, dict):
        for key, item in value.items():
            _short_strings(key, f"{where} key")
            _short_strings(item, f"{where}.{str(key)[:MAX_STRING_CHARS]}")


def parse_study_message(text, protocol, experience_choices) -> dict:
    """A page's study message as a checked dict; StudyInputError (one line, naming the field) otherwise.
    ``protocol``: the study's Protocol (its scales and survey); ``experience_choices``: the form's."""
    if not isinstance(text, str):
        raise StudyInputError("binary message from the study page: it sends JSON text only")
    if len(text) > MAX_STUDY_MESSAGE_BYTES:
        raise StudyInputError(f"message of {len(text)} characters: at most {MAX_STUDY_MESSAGE_BYTES}")
    try:
        message = json.loads(text)
    except ValueError as error:
        raise StudyInputError(f"not JSON ({error.msg} at character {error.pos})") from None
    if not isinstance(message, dict) or message.get("type") not in STUDY_FIELDS:
        kind = message.get("type") if isinstance(message, dict) else None
        raise StudyInputError(
            f"message type {str(kind)[:MAX_STRING_CHARS]!r}: must be one of {', '.join(STUDY_FIELDS)}"
        )
    kind = message["type"]
    _short_strings(message, kind)
    fields = STUDY_FIELDS[kind]
    for key in message:
        if key != "type" and key not in fields:
            extra = " (no names are stored)" if "name" in key.lower() else ""
            raise StudyInputError(f"{kind}: unknown field {key!r}{extra}; its fields are {', '.join(fields) or 'none'}")
    if kind == "form":
        experience, hours = message.get("experience"), message.get("hours")
        if experience not in experience_choices:
            raise StudyInputError(f"form experience {experience!r}: must be one of {', '.join(experience_choices)}")
        if hours is not None and (
            isinstance(hours, bool)
            or not isinstance(hours, (int, float))
            or not math.isfinite(hours)
            or not 0 <= hours <= MAX_HOURS
        ):
            raise StudyInputError(f"form hours {hours!r}: must be a number of hours from 0 to {MAX_HOURS:g}, or empty")
    elif kind == "score":
        _whole(message.get("index"), 0, 10_000, "score index")
        scale = protocol.difficulty
        _whole(message.get("value"), scale.low, scale.high, "difficulty score")
    elif kind == "survey":
        answers = message.get("answers")
        if not isinstance(answers, dict):
            raise StudyInputError("survey answers: must be a mapping of question name to score")
        asked = {q.name: q for q in protocol.survey}
        for name, value in answers.items():
            if name not in asked:
                raise StudyInputError(f"survey: unknown question {name!r}; the questions are {', '.join(asked)}")
            question = asked[name]
            _whole(value, question.low, question.high, f"survey answer {name}")
        missing = [name for name in asked if name not in answers]
        if missing:
            raise StudyInputError(f"survey: {', '.join(missing)} not answered")
    return message


def _static(name: str) -> bytes:
    return resources.files("drake_baxter.console").joinpath("static", name).read_bytes()


class StudyChannel:
    """The study page's side of the console server, for the runner on the main thread.

    :meth:`mount` (a ConsoleServer mount) adds ``/study`` (the page), ``/study.js`` and ``/study/ws``
    (which admits only the console's token and its own origin, as the console's ``/ws``). The runner
    calls :meth:`show` to set the screen, :meth:`wait` to block for a message of one kind, :meth:`poll`
    during a task; messages of another kind than the one awaited are refused by name."""

    def __init__(self, protocol, experience_choices):
        self.protocol, self.experience_choices = protocol, tuple(experience_choices)
        self._inbox: queue.Queue = queue.Queue(maxsize=256)
        self._lock = threading.Lock()
        self._screen = {"type": "screen", "screen": "wait", "text": "starting..."}
        self._clients: set = set()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._server = None
        self.rejected = 0
        self.refusals: list[str] = []

    # --- mounted on the console's server (its event loop) ---------------------------------------------
    def mount(self, app: web.Application, server) -> None:
        self._loop, self._server = asyncio.get_running_loop(), server
        page, script = _static("study.html"), _static("study.js")
        headers = {"Cache-Control": "no-store"}

        async def get_page(request):
            return web.Response(body=page, content_type="text/html", headers=headers)

        async def get_script(request):
            return web.Response(body=script, content_type="application/javascript", headers=headers)

        app.router.add_get("/study", get_page)
        app.router.add_get("/study.js", get_script)
        app.router.add_get("/study/ws", self._websocket)

    @property
    def url(self) -> str:
        """The participant's page (the console's URL, with its token, at /study)."""
        return self._server.url.replace("/?t=", "/study?t=", 1)

    async def _websocket(self, request):
        if not hmac.compare_digest(request.query.get("t", ""), self._server.token):
            self._count("token missing or wrong: not the page this study printed")
            raise web.HTTPForbidden(text="the study admits the page it printed only")
        origin = request.headers.get("Origin")
        if origin is not None and origin.rstrip("/") != f"{request.scheme}://{request.host}":
            self._count(f"origin {origin[:60]!r}: not this study's page")
            raise web.HTTPForbidden(text="the study admits its own page only")
        ws = web.WebSocketResponse(max_msg_size=2 * MAX_STUDY_MESSAGE_BYTES, heartbeat=None)
        await ws.prepare(request)
        with self._lock:
            screen = dict(self._screen)
        await ws.send_str(json.dumps(screen))
        self._clients.add(ws)
        try:
            async for message in ws:
                data = message.data if message.type in (WSMsgType.TEXT, WSMsgType.BINARY) else None
                if message.type == WSMsgType.ERROR:
                    break
                try:
                    checked = parse_study_message(data, self.protocol, self.experience_choices)
                except StudyInputError as error:
                    await ws.send_str(self._count(str(error)))
                    continue
                try:
                    self._inbox.put_nowait(checked)
                except queue.Full:
                    await ws.send_str(self._count(f"{checked['type']}: too many messages waiting"))
            if ws.close_code == 1009:
                self._count(f"message over {2 * MAX_STUDY_MESSAGE_BYTES} bytes: the socket was closed")
        finally:
            self._clients.discard(ws)
        return ws

    def _count(self, reason: str) -> str:
        with self._lock:
            self.rejected += 1
            self.refusals.append(reason)
            return json.dumps({"type": "refused", "reason": reason, "rejected": self.rejected})

    async def _send(self, text: str) -> None:
        for ws in list(self._clients):
            try:
                await ws.send_str(text)
            except (ConnectionError, RuntimeError):
                self._clients.discard(ws)

    def _broadcast(self, text: str, wait_s: float = 0.0) -> None:
        """Sends ``text`` to every open page; with ``wait_s``, waits (that long at most) until it is sent."""
        if self._loop is not None and not self._loop.is_closed():
            try:
                sent = asyncio.run_coroutine_threadsafe(self._send(text), self._loop)
            except RuntimeError:  # the loop closed in between: the study is ending
                return
            if wait_s > 0:
                try:
                    sent.result(wait_s)
                except Exception:  # noqa: BLE001 - a page that does not take it in time misses it
                    pass

    # --- from the runner's thread ---------------------------------------------------------------------
    def show(self, screen: str, **fields) -> None:
        """Sets the page's screen (every open page, and any that opens later); what the page sent for the
        screen before is refused (it no longer applies)."""
        with self._lock:
            self._screen = {"type": "screen", "screen": screen, **fields}
            text = json.dumps(self._screen, allow_nan=False)
        for stale in self._drain():
            self.refuse(f"{stale['type']}: sent for an earlier screen")
        self._broadcast(text, wait_s=2.0)  # in order, and sent before the study goes on (or ends)

    def refuse(self, reason: str) -> None:
        """A checked message the runner cannot use now (or that the study refuses): answered and counted."""
        self._broadcast(self._count(reason))

    def tell(self, kind: str, **fields) -> None:
        """Sends a passing message (``{"type": kind, ...}``: the task's clock) to every open page, without
        waiting; unlike :meth:`show` it is not the screen a page opened later gets."""
        self._broadcast(json.dumps({"type": kind, **fields}, allow_nan=False))

    def accept(self, kind: str) -> None:
        self._broadcast(json.dumps({"type": "accepted", "what": kind}))

    def _drain(self) -> list[dict]:
        found = []
        while True:
            try:
                found.append(self._inbox.get_nowait())
            except queue.Empty:
                return found

    def poll(self) -> list[dict]:
        """The messages waiting now (never blocks)."""
        return self._drain()

    def wait(self, kind: str) -> dict:
        """Blocks until the page sends a message of ``kind``; refuses the others by name. Signals
        (SIGINT, SIGTERM) still arrive: it wakes every 0.2 s."""
        while True:
            try:
                message = self._inbox.get(timeout=0.2)
            except queue.Empty:
                continue
            if message["type"] == kind:
                return message
            self.refuse(f"{message['type']}: not asked now (the page shows {self._screen['screen']})")
