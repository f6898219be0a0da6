// A zip archive's files, read in the browser: a campaign zipped by the lab goes up as one drive
// per file, each its own upload, so one bad file stops nothing and no server-side unpacking
// (with its zip bombs and half-written state) is needed. Reads the central directory (zip64
// too: campaigns pass 4 GB), and each entry only when its turn to upload comes: stored as is,
// deflated through the browser's own DecompressionStream, then checked against the size and
// CRC-32 the archive recorded.

const EOCD = 0x06054b50;
const ZIP64_LOCATOR = 0x07064b50;
const ZIP64_EOCD = 0x06064b50;
const CENTRAL = 0x02014b50;
const LOCAL = 0x04034b50;
const MAX_COMMENT = 0xffff;

async function bytesAt(file, start, length) {
  return new DataView(await file.slice(start, start + length).arrayBuffer());
}

function u64(view, at) {
  return Number(view.getBigUint64(at, true));
}

export function isZip(file) {
  return /\.zip$/i.test(file.name);
}

// Files a campaign folder holds but that are no drive: a copy's or an OS's leftovers.
export function isLeftover(path) {
  return path.split("/").some((part) => part.startsWith(".") || part === "__MACOSX");
}

// [{ path, open() -> Promise<Blob> }] for the archive's files (folders and leftovers
// left out). Throws an Error saying why when `file` is not a readable zip.
export async function zipEntries(file) {
  const tailLength = Math.min(file.size, 22 + MAX_COMMENT);
  const tail = await bytesAt(file, file.size - tailLength, tailLength);
  let eocd = -1;
  for (let i = tailLength - 22; i >= 0; i--) {
    if (tail.getUint32(i, true) === EOCD) { eocd = i; break; }
  }
  if (eocd < 0) throw new Error("not a zip archive (no end of central directory)");
  let count = tail.getUint16(eocd + 10, true);
  let size = tail.getUint32(eocd + 12, true);
  let offset = tail.getUint32(eocd + 16, true);
  const locator = eocd - 20;
  if (locator >= 0 && tail.getUint32(locator, true) === ZIP64_LOCATOR) {
    const record = await bytesAt(file, u64(tail, locator + 8), 56);
    if (record.getUint32(0, true) !== ZIP64_EOCD) throw new Error("damaged zip64 directory");
    count = u64(record, 32);
    size = u64(record, 40);
    offset = u64(record, 48);
  }
  if (offset + size > file.size) throw new Error("damaged zip archive (truncated directory)");
  const directory = await bytesAt(file, offset, size);
  const names = new TextDecoder();
  const entries = [];
  let at = 0;
  for (let n = 0; n < count; n++) {
    if (at + 46 > size || directory.getUint32(at, true) !== CENTRAL) {
      throw new Error("damaged zip archive (central directory)");
    }
    const flags = directory.getUint16(at + 8, true);
    const method = directory.getUint16(at + 10, true);
    const crc = directory.getUint32(at + 16, true);
    let packed = directory.getUint32(at + 20, true);
    let unpacked = directory.getUint32(at + 24, true);
    const nameLength = directory.getUint16(at + 28, true);
    const extraLength = directory.getUint16(at + 30, true);
    const commentLength = directory.getUint16(at + 32, true);
    let local = directory.getUint32(at + 42, true);
    const path = names.decode(new Uint8Array(directory.buffer, at + 46, nameLength));
    // zip64: the 32-bit fields that overflowed are in extra field 0x0001, in this order.
    for (let e = at + 46 + nameLength; e + 4 <= at + 46 + nameLength + extraLength;) {
      const id = directory.getUint16(e, true);
      const length = directory.getUint16(e + 2, true);
      if (id === 0x0001) {
        let f = e + 4;
        if (unpacked === 0xffffffff) { unpacked = u64(directory, f); f += 8; }
        if (packed === 0xffffffff) { packed = u64(directory, f); f += 8; }
        if (local === 0xffffffff) { local = u64(directory, f); }
      }
      e += 4 + length;
    }
    at += 46 + nameLength + extraLength + commentLength;
    if (path.endsWith("/") || isLeftover(path)) continue;
    entries.push({
      path,
      open: () => openEntry(file, { path, flags, method, crc, packed, unpacked, local }),
    });
  }
  return entries;
}

async function openEntry(file, entry) {
  if (entry.flags & 1) throw new Error("encrypted in the zip: unzip it first");
  if (entry.method !== 0 && entry.method !== 8) {
    throw new Error(`zip compression method ${entry.method} is not supported: zip it with deflate`);
  }
  const header = await bytesAt(file, entry.local, 30);
  if (header.getUint32(0, true) !== LOCAL) throw new Error("damaged in the zip (local header)");
  const start = entry.local + 30 + header.getUint16(26, true) + header.getUint16(28, true);
  const raw = file.slice(start, start + entry.packed);
  let blob;
  try {
    blob = entry.method === 0 ? raw
      : await new Response(raw.stream().pipeThrough(new DecompressionStream("deflate-raw"))).blob();
  } catch {
    throw new Error("damaged in the zip (its deflate data does not unpack)");
  }
  if (blob.size !== entry.unpacked || (await crc32(blob)) !== entry.crc) {
    throw new Error("damaged in the zip (its size or CRC-32 does not match)");
  }
  return blob;
}

let table = null;

async function crc32(blob) {
  if (!table) {
    table = new Uint32Array(256);
    for (let n = 0; n < 256; n++) {
      let c = n;
      for (let k = 0; k < 8; k++) c = c & 1 ? 0xedb88320 ^ (c >>> 1) : c >>> 1;
      table[n] = c >>> 0;
    }
  }
  let crc = 0xffffffff;
  const reader = blob.stream().getReader();
  for (;;) {
    const { done, value } = await reader.read();
    if (done) break;
    for (let i = 0; i < value.length; i++) crc = table[(crc ^ value[i]) & 0xff] ^ (crc >>> 8);
  }
  return (crc ^ 0xffffffff) >>> 0;
}
