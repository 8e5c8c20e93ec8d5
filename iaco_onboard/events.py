"""The planner's event sink: decisions and events to Python logging, a JSON-lines file, the
rerun recording and (as STATUSTEXT) the link."""

from __future__ import annotations

import json
import logging
from pathlib import Path

from firmware_iface import Link, Severity, StatusText

from .rerun_log import json_default

log = logging.getLogger("iaco_onboard")


class EventSink:
    """Decisions and events: Python logging, a JSON-lines file, rerun and STATUSTEXT."""

    def __init__(self, path: "str | Path | None", recorder, link: Link | None):
        self._fh = open(path, "a", buffering=1) if path else None
        self.recorder = recorder
        self.link = link
        self.records: list[dict] = []

    def emit(self, kind: str, t_s: float, reason: str, severity: Severity = Severity.INFO,
             send_text: bool = True, fields: dict | None = None, **data) -> dict:
        """Record one event; ``fields`` (e.g. a decision's as_dict()) and ``data`` are
        merged in, but ``kind``, ``t_s`` and ``reason`` always come from the arguments."""
        rec = {**(fields or {}), **data, "kind": kind, "t_s": round(float(t_s), 4), "reason": reason}
        self.records.append(rec)
        level = logging.WARNING if severity <= Severity.WARNING else logging.INFO
        log.log(level, "[t=%.2f] %s: %s", t_s, kind, reason)
        if self._fh:
            self._fh.write(json.dumps(rec, default=json_default) + "\n")
        self.recorder.log_decision(t_s, rec, level="WARN" if severity <= Severity.WARNING else "INFO")
        if send_text and self.link is not None:
            try:
                self.link.send(StatusText(max(0, int(t_s * 1e6)), severity, reason[:StatusText.MAX_CHARS]))
            except Exception as exc:  # a failing link must not stop the planner's bookkeeping
                log.debug("status text not sent: %s", exc)
        return rec

    def close(self) -> None:
        if self._fh:
            self._fh.close()
            self._fh = None
