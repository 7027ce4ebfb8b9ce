// The page's side of the heartbeat (heartbeat.js) with a fake Worker: one worker per
// session, kept across the hop to the live page, gone once the worker says the session ended.
import assert from "node:assert/strict";
import { beforeEach, test } from "node:test";

class FakeWorker {
  static made = [];
  constructor(url) { this.url = url; this.messages = []; this.terminated = false; this.onmessage = null; FakeWorker.made.push(this); }
  postMessage(message) { this.messages.push(message); }
  terminate() { this.terminated = true; }
  answer(data) { this.onmessage({ data: { stats: { sent: 1 }, ...data } }); }
}

globalThis.Worker = FakeWorker;
globalThis.window = { exoStats: {} };
const stored = new Map([["exo_csrf", "csrf-1"]]);
globalThis.sessionStorage = { getItem: (key) => stored.get(key) ?? null, setItem: (key, value) => stored.set(key, String(value)) };
const { PAGE_ID, estopHeartbeat, keptByThisTab, startHeartbeat, stopHeartbeat } = await import("../heartbeat.js");

beforeEach(() => {
  stopHeartbeat();
  FakeWorker.made.length = 0;
});

test("one worker per session, told its session, its token and its period", () => {
  startHeartbeat(3);
  startHeartbeat(3); // the live page taking over the new-session screen's heartbeat
  assert.equal(FakeWorker.made.length, 1);
  const [w] = FakeWorker.made;
  assert.equal(w.url, "/heartbeat-worker.js");
  assert.deepEqual(w.messages, [{ sessionId: 3, csrf: "csrf-1", periodMs: 200, pageId: PAGE_ID }]);
  assert.equal(window.exoStats.heartbeatSession, 3);
  startHeartbeat(4);
  assert.equal(w.terminated, true);
  assert.equal(FakeWorker.made.length, 2);
});

test("the worker saying the session ended ends the heartbeat", () => {
  startHeartbeat(5);
  const [w] = FakeWorker.made;
  w.answer({ ok: false, status: 409, ended: true });
  assert.equal(w.terminated, true);
  assert.equal(window.exoStats.heartbeatSession, null);
  estopHeartbeat(5);
  assert.equal(w.messages.length, 1, "nothing sent to an ended worker");
});

test("a failing beat is reported, the session's end is not", () => {
  const failures = [];
  startHeartbeat(6, (status) => failures.push(status));
  const [w] = FakeWorker.made;
  w.answer({ ok: false, status: 500 });
  w.answer({ ok: true, status: 200 });
  w.answer({ ok: false, status: 409, ended: true });
  assert.deepEqual(failures, [500]);
  assert.deepEqual(window.exoStats.heartbeat, { sent: 1 });
});

test("an ended message from a worker already replaced leaves the new one running", () => {
  startHeartbeat(7);
  const [old] = FakeWorker.made;
  const lateHandler = old.onmessage;
  startHeartbeat(8);
  lateHandler({ data: { stats: {}, ok: false, status: 409, ended: true } });
  assert.equal(FakeWorker.made[1].terminated, false);
  assert.equal(window.exoStats.heartbeatSession, 8);
});

test("the page's E-STOP goes to the running session's worker only", () => {
  startHeartbeat(9);
  estopHeartbeat(10);
  estopHeartbeat(9);
  assert.deepEqual(FakeWorker.made[0].messages.at(-1), { estop: true });
  assert.equal(FakeWorker.made[0].messages.length, 2);
});

test("the loop's state is passed on from answers to beats sent after the page's E-STOP only", () => {
  const states = [];
  startHeartbeat(11, null, (state) => states.push(state));
  const [w] = FakeWorker.made;
  w.answer({ ok: true, status: 200, state: "running", afterEstop: false });
  w.answer({ ok: true, status: 200, state: "estopped", afterEstop: true });
  w.answer({ ok: false, status: 500, state: null, afterEstop: true });
  assert.deepEqual(states, ["estopped"]);
});

test("the page's own id: one per loaded page, sent with the beats", () => {
  assert.match(PAGE_ID, /^[0-9a-f-]{32,36}$/);
  startHeartbeat(11);
  assert.equal(FakeWorker.made[0].messages[0].pageId, PAGE_ID);
  assert.equal(keptByThisTab(11), true, "a reloaded page can tell its tab kept it running");
  assert.equal(keptByThisTab(12), false);
});

test("another page taking the session over ends this page's heartbeat and says why", () => {
  const taken = [];
  startHeartbeat(13, null, null, (reason) => taken.push(reason));
  const [w] = FakeWorker.made;
  w.answer({ ok: false, status: 4409, takenOver: true, reason: "controlled from another page" });
  assert.equal(w.terminated, true);
  assert.equal(window.exoStats.heartbeatSession, null);
  assert.deepEqual(taken, ["controlled from another page"]);
});
