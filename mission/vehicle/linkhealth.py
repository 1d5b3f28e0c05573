"""How good the link to the vehicle is, as a ground station shows it: loss each way, latency, silences.

- Downlink loss (vehicle to us) from the MAVLink sequence numbers of the autopilot's own frames: each
  frame carries its sender's 8-bit counter, so a jump of k means k - 1 frames lost on the way. Only the
  pymavlink backend sees sequence numbers (MAVSDK's API does not expose them): with MAVSDK it is None.
- Uplink loss (us to the vehicle) has no counter we can read on a Solo (its Wi-Fi sends no RADIO_STATUS):
  it is estimated from the requests that went unanswered (a command resent, a parameter read asked
  again) and the downlink loss: a request and its answer both get through with (1 - up) * (1 - down).
  RADIO_STATUS, where a radio sends it (SiK and similar telemetry radios), is kept as it came.
- Round-trip time from TIMESYNC (ArduPilot answers one whose tc1 is 0) and from first-try command acks.
- The longest silence: the longest time without any frame from the autopilot.

The verdict before arming (:func:`assess`), on the measured downlink loss and the round trip: a warning
above WARN, a refusal without ``--yes`` above REFUSE, and a refusal even with it above NEVER (documented in
docs/flying.md, "Flying at range").
"""
from __future__ import annotations

import collections
import statistics
import time
from dataclasses import dataclass, field

WINDOW_S = 30.0  # recent loss: over the last this many seconds
# (downlink or uplink loss, round trip s): above WARN a warning, above REFUSE no flight without --yes,
# above NEVER no flight at all (telemetry that poor cannot watch a flying vehicle).
WARN = (0.10, 0.5)
REFUSE = (0.25, 1.0)
NEVER = (0.45, 2.0)
MIN_FRAMES = 100  # fewer frames seen than this: too early to judge the loss


@dataclass
class LinkHealth:
    frames: int = 0
    lost: int = 0
    requests: int = 0  # requests that expect an answer (each try)
    unanswered: int = 0  # tries that got none
    rtt_s: list = field(default_factory=list)
    radio: dict | None = None
    longest_silence_s: float = 0.0
    _last_seq: int | None = None
    _last_rx: float | None = None
    _bins: collections.deque = field(default_factory=collections.deque)  # (second, frames, lost)

    def frame(self, seq: int | None, now: float | None = None) -> None:
        """One frame of the autopilot's, with its sequence number (None where the backend hides it)."""
        now = time.monotonic() if now is None else now
        if self._last_rx is not None:
            self.longest_silence_s = max(self.longest_silence_s, now - self._last_rx)
        self._last_rx = now
        if seq is None:
            return
        lost = 0
        if self._last_seq is not None:
            jump = (seq - self._last_seq) % 256
            if jump == 0 or jump > 128:
                return  # a duplicate, or one that came late: nothing lost, not counted twice
            lost = jump - 1
        self._last_seq = seq
        self.frames += 1 + lost
        self.lost += lost
        second = int(now)
        if self._bins and self._bins[-1][0] == second:
            _, f, lo = self._bins[-1]
            self._bins[-1] = (second, f + 1 + lost, lo + lost)
        else:
            self._bins.append((second, 1 + lost, lost))
        while self._bins and self._bins[0][0] < second - WINDOW_S:
            self._bins.popleft()

    def request(self, answered: bool) -> None:
        self.requests += 1
        self.unanswered += 0 if answered else 1

    def round_trip(self, seconds: float) -> None:
        self.rtt_s.append(seconds)
        del self.rtt_s[:-200]

    def radio_status(self, fields: dict) -> None:
        self.radio = {k: fields.get(k) for k in ("rssi", "remrssi", "txbuf", "noise", "remnoise", "rxerrors", "fixed")}

    @property
    def down_loss(self) -> float | None:
        return self.lost / self.frames if self.frames >= MIN_FRAMES else None

    @property
    def recent_down_loss(self) -> float | None:
        f = sum(b[1] for b in self._bins)
        return sum(b[2] for b in self._bins) / f if f >= MIN_FRAMES else None

    @property
    def up_loss(self) -> float | None:
        """Estimated: 1 - (answered share) / (1 - downlink loss); None until 10 requests went out."""
        if self.requests < 10 or self.down_loss is None:
            return None
        through = (self.requests - self.unanswered) / self.requests
        return min(1.0, max(0.0, 1.0 - through / max(1e-9, 1.0 - self.down_loss)))

    @property
    def rtt_median_s(self) -> float | None:
        return statistics.median(self.rtt_s) if self.rtt_s else None

    def silence_now(self, now: float | None = None) -> float:
        return float("inf") if self._last_rx is None else (time.monotonic() if now is None else now) - self._last_rx

    def to_dict(self) -> dict:
        r = lambda v, n=3: None if v is None else round(v, n)  # noqa: E731
        return {"downlink_loss": r(self.down_loss), "downlink_loss_recent": r(self.recent_down_loss),
                "uplink_loss_estimate": r(self.up_loss), "frames": self.frames, "frames_lost": self.lost,
                "requests": self.requests, "requests_unanswered": self.unanswered,
                "rtt_median_s": r(self.rtt_median_s), "rtt_max_s": r(max(self.rtt_s) if self.rtt_s else None),
                "rtt_samples": len(self.rtt_s), "longest_silence_s": r(self.longest_silence_s, 2),
                "radio_status": self.radio}


def assess(health: LinkHealth) -> tuple[str, str | None]:
    """("ok" | "warn" | "refuse" | "never", the reason) from the measured downlink loss (over the whole link and
    the last WINDOW_S) and the round trip. A link loses about as much each way; the uplink's estimate is shown,
    not judged on."""
    # The measured loss only: the uplink's is an estimate (a slow answer to an early resend counts as a loss).
    loss = max(v for v in (health.recent_down_loss, health.down_loss, 0.0) if v is not None)
    rtt = health.rtt_median_s or 0.0
    for verdict, (max_loss, max_rtt) in (("never", NEVER), ("refuse", REFUSE), ("warn", WARN)):
        if loss > max_loss or rtt > max_rtt:
            why = (f"loss {loss:.0%} (over {max_loss:.0%})" if loss > max_loss else
                   f"round trip {rtt * 1000:.0f} ms (over {max_rtt * 1000:.0f} ms)")
            return verdict, why
    return "ok", None
