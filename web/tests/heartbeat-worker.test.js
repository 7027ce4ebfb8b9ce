// The heartbeat worker (heartbeat-worker.js) run in node with a fake network and fake timers:
// it beats while the session runs and stops for good at the first POST answered 409.
import assert from "node:assert/strict";
import { beforeEach, mock, test } from "node:test";

class FakeSocket {
  static OPEN = 1;
  static made = [];
  constructor(url) { this.url = url; this.readyState = FakeSocket.OPEN; this.sent = []; this.closed = false; FakeSocket.made.push(this); }
  send(text) { this.sent.push(text); }
  close() { this.closed = true; this.readyState = 3; }
}

// What the server answers each POST, in order (then the last one again).
let answers = [];
const posts = [];
const posted = [];
globalThis.location = { protocol: "http:", host: "console.test" };
globalThis.WebSocket = FakeSocket;
globalThis.postMessage = (message) => posted.push(message);
const fakeFetch = (url, init) => {
  posts.push({ url, init });
  const status = answers.length > 1 ? answers.shift() : answers[0];
  if (status === "network") return Promise.reject(new TypeError("offline"));
  return Promise.resolve({ ok: status < 300, status, json: () => Promise.resolve({ state: loopState }) });
};
// The loop's state each answer carries.
let loopState = "running";
globalThis.fetch = fakeFetch;
globalThis.onmessage = null;
mock.timers.enable({ apis: ["setInterval", "setTimeout"] });
await import("../heartbeat-worker.js");
const worker = globalThis.onmessage;

const settle = () => new Promise((done) => setImmediate(done));
const start = (sessionId) => worker({ data: { sessionId, csrf: "token", periodMs: 200 } });
/** Let ``ms`` of the worker's time pass, its answers delivered as they come. */
async function pass(ms) {
  for (let t = 0; t < ms; t += 50) {
    mock.timers.tick(50);
    await settle();
  }
}

beforeEach(() => {
  worker({ data: { stop: true } });
  globalThis.fetch = fakeFetch;
  loopState = "running";
  posts.length = 0; posted.length = 0; FakeSocket.made.length = 0;
});

test("while the session runs it posts every period and beats on its socket", async () => {
  answers = [200];
  start(3);
  await settle();
  await pass(1000);
  assert.equal(posts.length, 6); // one at once, then every 200 ms
  assert.ok(posts.every((p) => p.url === "/api/v1/sessions/3/heartbeat" && p.init.method === "POST"));
  assert.equal(posts[0].init.headers["X-CSRF-Token"], "token");
  assert.equal(FakeSocket.made[0].url, "ws://console.test/api/v1/sessions/3/heartbeat");
  assert.equal(FakeSocket.made[0].sent.filter((m) => m === "beat").length, 10);
  assert.ok(posted.every((m) => m.ok && !m.ended));
});

test("the first POST answered 409 stops both paths and says the session ended", async () => {
  answers = [200, 200, 409];
  start(4);
  await settle();
  await pass(400);
  assert.equal(posts.length, 3);
  assert.deepEqual(posted.map((m) => [m.status, Boolean(m.ended)]), [[200, false], [200, false], [409, true]]);
  const socket = FakeSocket.made[0];
  assert.equal(socket.closed, true);
  const beats = socket.sent.length;
  await pass(5000);
  assert.equal(posts.length, 3, "no POST after the 409");
  assert.equal(socket.sent.length, beats, "no beat on the socket after the 409");
  assert.equal(posted.length, 3);
});

test("a failure that is not the session's end keeps it beating", async () => {
  answers = [500, 401, "network", 200];
  start(5);
  await settle();
  await pass(1000);
  assert.equal(posts.length, 6);
  assert.deepEqual(posted.slice(0, 3).map((m) => [m.ok, m.status]), [[false, 500], [false, 401], [false, 0]]);
  assert.ok(posted.every((m) => !m.ended));
});

test("a 409 answering the previous session's beat does not stop the next one", async () => {
  let release;
  answers = [200];
  globalThis.fetch = (url, init) => {
    posts.push({ url, init });
    if (url.includes("/6/")) return new Promise((done) => { release = () => done({ ok: false, status: 409 }); });
    return Promise.resolve({ ok: true, status: 200, json: () => Promise.resolve({ state: "running" }) });
  };
  start(6);
  start(7);
  release();
  await settle();
  await pass(1000);
  assert.ok(posted.every((m) => !m.ended));
  assert.equal(posts.filter((p) => p.url.includes("/7/")).length, 6);
});

test("an E-STOP beats at once, and only answers to beats sent after it count for it", async () => {
  answers = [200];
  start(8);
  await settle();
  assert.equal(posts.length, 1);
  assert.deepEqual(posted.map((m) => [m.state, m.afterEstop]), [["running", false]]);
  worker({ data: { estop: true } });
  assert.deepEqual(FakeSocket.made[0].sent, ["estop"]);
  assert.equal(posts.length, 2, "a beat at once");
  loopState = "estopped";
  await settle();
  await pass(100);
  assert.equal(posts.length, 7, "and five more within 100 ms (15, 30, 50, 75, 100)");
  await pass(100);
  assert.equal(posts.length, 9, "then the kick at 150 ms and the regular beat at 200 ms");
  assert.ok(posted.slice(1).every((m) => m.afterEstop && m.state === "estopped"));
  assert.ok(posted.every((m) => Number.isFinite(m.at)), "each answer says when the worker had it");
});

test("the socket's answer to the E-STOP is the loop's state, for the latest press only", async () => {
  answers = [200];
  start(10);
  await settle();
  const [socket] = FakeSocket.made;
  posted.length = 0;
  // an answer that came before any press (none is sent, but one could be late) counts for none
  socket.onmessage({ data: "running" });
  assert.deepEqual(posted.map((m) => [m.state, m.afterEstop]), [["running", false]]);
  worker({ data: { estop: true } });
  socket.onmessage({ data: "estopped" });
  const last = posted.at(-1);
  assert.deepEqual([last.ok, last.status, last.state, last.afterEstop], [true, 200, "estopped", true]);
  // a binary frame is not an answer
  const before = posted.length;
  socket.onmessage({ data: new ArrayBuffer(1) });
  assert.equal(posted.length, before);
});

test("an E-STOP after the session's end posts nothing", async () => {
  answers = [409];
  start(9);
  await settle();
  worker({ data: { estop: true } });
  await pass(500);
  assert.equal(posts.length, 1);
});

test("the beats carry the page's id, and a close for another page's control stops it all", async () => {
  answers = [200];
  worker({ data: { sessionId: 8, csrf: "token", periodMs: 200, pageId: "page-1" } });
  await settle();
  const [socket] = FakeSocket.made;
  assert.equal(socket.url, "ws://console.test/api/v1/sessions/8/heartbeat?page=page-1");
  assert.equal(posts[0].init.headers["X-Console-Page"], "page-1");
  // Another page took the session over: the server closes this page's socket with 4409.
  socket.onclose({ code: 4409, reason: "controlled from another page" });
  const told = posted.find((m) => m.takenOver);
  assert.deepEqual([told.status, told.reason], [4409, "controlled from another page"]);
  const before = posts.length;
  await pass(1000);
  assert.equal(posts.length, before, "no beat after another page took over");
});
