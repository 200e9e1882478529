// Runs a wasm32-wasip1 build of the mft crate's bench example under Node's WASI, so the CPU
// path's sampling time in wasm can be measured without a browser:
//
//   cargo build --release -p mft --example bench --target wasm32-wasip1
//   node web/bench-wasi.mjs target/wasm32-wasip1/release/examples/bench.wasm --sample-only
//
// Arguments after the .wasm path are passed to the example.
import { readFile } from 'node:fs/promises';
import { WASI } from 'node:wasi';
import { argv, env, exit } from 'node:process';

const [, , wasmPath, ...args] = argv;
if (!wasmPath) {
  console.error('usage: node web/bench-wasi.mjs BENCH.wasm [ARGS...]');
  exit(2);
}
const wasi = new WASI({ version: 'preview1', args: ['bench', ...args], env, preopens: {} });
const module = await WebAssembly.compile(await readFile(wasmPath));
const instance = await WebAssembly.instantiate(module, wasi.getImportObject());
exit(wasi.start(instance));
