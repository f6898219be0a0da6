// Where the login page sends a signed-in browser (static/js/next.js): this site only, read by
// the URL parser the browser navigates with (node's is the same WHATWG parser).
import { strict as assert } from "node:assert";
import { test } from "node:test";

import { nextPath } from "../../static/js/next.js";

const ORIGIN = "http://127.0.0.1:8000";
const search = (next) => `?next=${encodeURIComponent(next)}`;

test("a next that would leave the site goes home", () => {
  for (const next of ["/\t/evil.example/", "/\n/evil.example/", "/\r\\evil.example/", "//evil.example",
    "/\\evil.example", "https://evil.example/", "javascript:alert(1)", "http://127.0.0.1:9/x"]) {
    assert.equal(nextPath(search(next), ORIGIN), "/", JSON.stringify(next));
  }
  assert.equal(nextPath("?next=%2F%09%2Fevil.example%2F", ORIGIN), "/", "the probe's URL as sent");
  assert.equal(nextPath("", ORIGIN), "/", "no next: home");
});

test("a path on this site is kept", () => {
  assert.equal(nextPath(search("/vehicles/3"), ORIGIN), "/vehicles/3");
  assert.equal(nextPath(search("/drives/7?wheel=FL#plot"), ORIGIN), "/drives/7?wheel=FL#plot");
  assert.equal(nextPath(search("evil.example"), ORIGIN), "/evil.example", "a relative path stays here");
});
