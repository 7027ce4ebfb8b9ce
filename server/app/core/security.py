"""Passwords (Argon2id), opaque tokens (stored only as their SHA-256) and the sign-in throttle."""

from __future__ import annotations

import hashlib
import secrets
import threading
import time
from collections import deque
from collections.abc import Callable

from argon2 import PasswordHasher, Type
from argon2.exceptions import InvalidHashError, VerificationError, VerifyMismatchError


class Passwords:
    """Argon2id hashing (argon2-cffi). The defaults are argon2-cffi's, RFC 9106's
    low-memory profile (t = 3, 64 MiB); a deployment may raise them, tests lower them."""

    def __init__(self, time_cost: int = 3, memory_kib: int = 65536) -> None:
        self._hasher = PasswordHasher(time_cost=time_cost, memory_cost=memory_kib,
                                      type=Type.ID)
        # Verified against when the user does not exist, so timing does not tell.
        self._dummy = self._hasher.hash("not a password")

    def hash(self, password: str) -> str:
        return self._hasher.hash(password)

    def verify(self, password_hash: str | None, password: str) -> bool:
        try:
            ok = self._hasher.verify(password_hash or self._dummy, password)
        except (VerifyMismatchError, VerificationError, InvalidHashError):
            return False
        return ok and password_hash is not None


def new_token() -> str:
    return secrets.token_urlsafe(32)


def token_hash(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


class LoginThrottle:
    """Failed sign-ins slow down whoever fails, not the account they aim at.

    * Per (account, address) pair: after ``free`` failures, each further attempt must wait
      ``delay · 2^(k − free)`` seconds after the k-th failure (capped at ``window``); a right
      password from that pair also waits, or guessing would go on at full speed.
    * Per address: ``per_address`` failures within ``window`` (any accounts) make that
      address wait out the window.

    No rule counts an account's failures alone: a right password from an address that has
    not failed is never refused, so nobody can lock another person out by failing on purpose.
    A success clears its pair only (the address count stays: logging into one's own account
    must not reset a spraying address). ``clock`` is passed in so tests step time.
    """

    def __init__(self, per_address: int, window: float, free: int = 3, delay: float = 1.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.per_address = per_address
        self.window = window
        self.free = free
        self.delay = delay
        self._clock = clock
        self._pairs: dict[tuple[str, str], tuple[int, float]] = {}  # count, last failure
        self._addresses: dict[str, deque[float]] = {}
        self._lock = threading.Lock()

    def _recent(self, address: str, now: float) -> deque[float]:
        q = self._addresses.setdefault(address, deque())
        while q and now - q[0] > self.window:
            q.popleft()
        return q

    def _pair_wait(self, key: tuple[str, str], now: float) -> float:
        count, last = self._pairs.get(key, (0, 0.0))
        if now - last > self.window:
            self._pairs.pop(key, None)
            return 0.0
        if count < self.free:
            return 0.0
        wait = min(self.delay * 2.0 ** (count - self.free), self.window)
        return max(0.0, last + wait - now)

    def retry_after(self, account: str, address: str) -> float:
        """[s] until this account may be tried from this address (0: now)."""
        now = self._clock()
        with self._lock:
            q = self._recent(address, now)
            by_address = self.window - (now - q[0]) if len(q) >= self.per_address else 0.0
            return max(by_address, self._pair_wait((account, address), now))

    def failed(self, account: str, address: str) -> None:
        now = self._clock()
        with self._lock:
            self._recent(address, now).append(now)
            count, last = self._pairs.get((account, address), (0, now))
            if now - last > self.window:
                count = 0
            self._pairs[(account, address)] = (count + 1, now)
            # Bounded memory under a spray of names or addresses: forget the stalest.
            if len(self._pairs) > 100_000:
                for pair in sorted(self._pairs, key=lambda k: self._pairs[k][1])[:10_000]:
                    del self._pairs[pair]
            if len(self._addresses) > 100_000:
                for addr in [a for a, q in self._addresses.items() if not q][:50_000]:
                    del self._addresses[addr]

    def succeeded(self, account: str, address: str) -> None:
        with self._lock:
            self._pairs.pop((account, address), None)
