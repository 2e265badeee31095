// Run a MicroPython script under the official WebAssembly port with byte-level stdio.
//
//   node run.mjs PACKAGE_DIR [-X heapsize=N] [--path DIR]... SCRIPT.py
//
// PACKAGE_DIR holds node_modules/@micropython/micropython-webassembly-pyscript
// (installed by mk/onboard.mk into .tools/mpy-wasm).  Every *.py under each
// --path DIR is copied into the port's in-memory filesystem under /lib (which
// is on its sys.path), keeping sub-folders (packages).  stdin is read from
// fd 0 with fs.readSync (chunks, handed out a byte per request), because Node's own stdin
// stream decoding is not binary-safe; stdout/stderr bytes go out unchanged.
import fs from "node:fs";
import path from "node:path";
import { pathToFileURL } from "node:url";

const args = process.argv.slice(2);
const pkgDir = args.shift();
let heapsize = 256 * 1024;
const paths = [];
let script = null;
while (args.length) {
  const a = args.shift();
  if (a === "-X") {
    const v = args.shift();
    const m = /^heapsize=(\d+)([kKmM]?)$/.exec(v || "");
    if (!m) { process.stderr.write(`run.mjs: bad -X ${v}\n`); process.exit(2); }
    heapsize = parseInt(m[1], 10) * ({ k: 1024, K: 1024, m: 1048576, M: 1048576 }[m[2]] || 1);
  } else if (a === "--path") {
    paths.push(args.shift());
  } else {
    script = a;
  }
}
if (!pkgDir || !script) {
  process.stderr.write("usage: node run.mjs PACKAGE_DIR [-X heapsize=N] [--path DIR]... SCRIPT.py\n");
  process.exit(2);
}
const entry = path.join(pkgDir, "node_modules", "@micropython",
  "micropython-webassembly-pyscript", "micropython.mjs");
const { loadMicroPython } = await import(pathToFileURL(path.resolve(entry)).href);

// Output is gathered and written when the program waits for input or ends,
// so a record costs one write, not one per byte.
let pending = [];
function flushOut() {
  if (pending.length) {
    fs.writeSync(1, Buffer.from(pending));
    pending = [];
  }
}
// Input is read in chunks (a pipe read returns what is there, blocking only
// when nothing is) and handed out one byte per request.
const inBuf = Buffer.alloc(65536);
const nap = new Int32Array(new SharedArrayBuffer(4));
let inLen = 0;
let inPos = 0;
let inEof = false;
function stdin() {
  if (inPos >= inLen) {
    if (inEof) return null;
    flushOut();
    for (;;) {
      try {
        inLen = fs.readSync(0, inBuf, 0, inBuf.length, null);
        inPos = 0;
        break;
      } catch (e) {
        if (e.code === "EAGAIN") { Atomics.wait(nap, 0, 0, 1); continue; }  // non-blocking fd: nap 1 ms
        if (e.code === "EOF") { inLen = 0; break; }
        throw e;
      }
    }
    if (inLen === 0) { inEof = true; return null; }
  }
  return inBuf[inPos++];
}
const mp = await loadMicroPython({
  heapsize,
  stdin,
  stdout: (data) => { for (const b of data) pending.push(b); },
  stderr: (data) => { flushOut(); fs.writeSync(2, data); },
  linebuffer: false,
});

function copyTree(FS, src, dst) {
  for (const ent of fs.readdirSync(src, { withFileTypes: true })) {
    const s = path.join(src, ent.name);
    const d = dst + "/" + ent.name;
    if (ent.isDirectory()) {
      if (ent.name === "node_modules" || ent.name === "__pycache__") continue;
      try { FS.mkdir(d); } catch (e) { /* exists */ }
      copyTree(FS, s, d);
    } else if (ent.name.endsWith(".py")) {
      FS.writeFile(d, fs.readFileSync(s));
    }
  }
}
try { mp.FS.mkdir("/lib"); } catch (e) { /* exists */ }
for (const p of paths) copyTree(mp.FS, p, "/lib");

try {
  mp.runPython(fs.readFileSync(script, "utf8"));
  flushOut();
} catch (e) {
  flushOut();
  process.stderr.write(String(e && e.message ? e.message : e) + "\n");
  process.exit(1);
}
