// The browser's zip reader (static/js/zip.js) on archives Python's zipfile wrote (make_zips.py).
import { strict as assert } from "node:assert";
import { execFileSync } from "node:child_process";
import { mkdtempSync, openAsBlob, readFileSync } from "node:fs";
import { tmpdir } from "node:os";
import { join } from "node:path";
import { test } from "node:test";
import { fileURLToPath } from "node:url";

import { isLeftover, isZip, zipEntries } from "../../static/js/zip.js";

const here = fileURLToPath(new URL(".", import.meta.url));
const dir = mkdtempSync(join(tmpdir(), "zips-"));
execFileSync(process.env.PYTHON || "python3", [join(here, "make_zips.py"), dir]);
const archive = (name) => openAsBlob(join(dir, name));
const text = async (blob) => Buffer.from(await blob.arrayBuffer()).toString();

test("a campaign zip gives its drives, deflated and stored, without folders or leftovers", async () => {
  const entries = await zipEntries(await archive("campaign.zip"));
  assert.deepEqual(entries.map((e) => e.path), ["day1/a.csv", "day1/b.csv"]);
  assert.equal(await text(await entries[0].open()), readFileSync(join(dir, "a.csv"), "utf8"), "deflated");
  assert.equal(await text(await entries[1].open()), readFileSync(join(dir, "b.csv"), "utf8"), "stored");
});

test("zip64 sizes, offsets and end record are read", async () => {
  const bytes = readFileSync(join(dir, "zip64.zip"));
  assert.ok(bytes.includes(Buffer.from([0x50, 0x4b, 0x06, 0x06])), "the fixture has a zip64 end record");
  const entries = await zipEntries(await archive("zip64.zip"));
  assert.deepEqual(entries.map((e) => e.path), ["a.csv", "b.csv"]);
  assert.equal(await text(await entries[0].open()), readFileSync(join(dir, "a.csv"), "utf8"));
  assert.equal(await text(await entries[1].open()), readFileSync(join(dir, "b.csv"), "utf8"));
});

test("a damaged member is refused by its CRC-32, and only that member", async () => {
  const entries = await zipEntries(await archive("damaged.zip"));
  await assert.rejects(entries[1].open(), /damaged in the zip \(its size or CRC-32 does not match\)/);
  assert.ok((await entries[0].open()).size > 0, "the other member still opens");
});

test("a file that is no zip says so", async () => {
  await assert.rejects(zipEntries(await archive("not-a.zip")), /not a zip archive/);
});

test("names: a zip by its extension, leftovers by any hidden part or __MACOSX", () => {
  assert.ok(isZip({ name: "Campaign.ZIP" }) && !isZip({ name: "a.zip.csv" }));
  assert.ok(isLeftover("__MACOSX/a.csv") && isLeftover("day1/.DS_Store") && isLeftover(".git/x"));
  assert.ok(!isLeftover("day1/a.csv") && !isLeftover("a.b/c.csv"));
});
