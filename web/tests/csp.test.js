// The console's modules keep to the server's Content-Security-Policy (script-src 'self', no
// inline styles or handlers): nothing builds markup from strings or sets a style attribute.
import assert from "node:assert/strict";
import { readFileSync, readdirSync } from "node:fs";
import { test } from "node:test";

const WEB = new URL("../", import.meta.url);
const modules = ["", "screens/", "components/"].flatMap((dir) =>
  readdirSync(new URL(dir, WEB)).filter((f) => f.endsWith(".js")).map((f) => `${dir}${f}`));

test("the console's modules are all found", () => {
  for (const f of ["app.js", "router.js", "heartbeat.js", "screens/live.js", "components/page.js"]) assert.ok(modules.includes(f), f);
});

test("no module writes markup, a style attribute or an inline handler", () => {
  const refused = [/\.innerHTML\b/, /\.outerHTML\b/, /insertAdjacentHTML/, /document\.write/, /setAttribute\(\s*["'](style|on\w+)["']/,
    /\beval\(/, /new Function\(/, /\bstyle:\s*["'`]/];
  for (const f of modules) {
    const text = readFileSync(new URL(f, WEB), "utf8");
    for (const pattern of refused) assert.doesNotMatch(text, pattern, `${f}: ${pattern}`);
  }
});

test("modules import only the console's own files (no build step, no bare names)", () => {
  for (const f of modules) {
    const text = readFileSync(new URL(f, WEB), "utf8");
    for (const [, spec] of text.matchAll(/^import[^"']*["']([^"']+)["']/gm)) {
      assert.ok(spec.startsWith("./") || spec.startsWith("../") || spec.startsWith("/node_modules/"), `${f} imports ${spec}`);
    }
  }
});
