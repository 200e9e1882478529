// The Khronos glTF validator (npm `gltf-validator`) on GLB files: `node gltf-validate.mjs A.glb
// [B.glb ...]` prints each file's counts of errors, warnings, infos and hints and every issue,
// and exits 1 when a file has an error. The browser test reuses `validateGlb`.
//
// The validator is a devDependency of the tests (`npm ci` here installs it); $GLTF_VALIDATOR_DIR (a
// folder where `npm install gltf-validator` ran) takes precedence.
import { createRequire } from 'node:module';
import { existsSync, readFileSync } from 'node:fs';
import path from 'node:path';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));

/** The validator module, or null (with the reason) where it is not installed. */
export function loadValidator() {
  const dirs = [process.env.GLTF_VALIDATOR_DIR, here].filter(Boolean);
  for (const dir of dirs) {
    if (!existsSync(path.join(dir, 'node_modules/gltf-validator/package.json'))) continue;
    return { validator: createRequire(path.join(dir, 'package.json'))('gltf-validator'), from: dir };
  }
  return { validator: null, from: `gltf-validator is not installed in ${dirs.join(' or ')} (npm install gltf-validator there)` };
}

/** Validates GLB bytes: `{ errors, warnings, infos, hints, issues: [{ severity, code, message, pointer }], version }`. */
export async function validateGlb(validator, bytes, uri) {
  const report = await validator.validateBytes(new Uint8Array(bytes), { uri, format: 'glb', maxIssues: 0, writeTimestamp: false });
  const names = ['error', 'warning', 'info', 'hint'];
  return {
    version: report.validatorVersion,
    errors: report.issues.numErrors,
    warnings: report.issues.numWarnings,
    infos: report.issues.numInfos,
    hints: report.issues.numHints,
    issues: report.issues.messages.map((m) => ({ severity: names[m.severity] || String(m.severity), code: m.code, message: m.message, pointer: m.pointer || '' })),
    info: report.info,
  };
}

export function summary(r) {
  return `${r.errors} errors, ${r.warnings} warnings, ${r.infos} infos, ${r.hints} hints`;
}

if (process.argv[1] && path.resolve(process.argv[1]) === fileURLToPath(import.meta.url)) {
  const files = process.argv.slice(2);
  if (!files.length) { console.error('usage: node gltf-validate.mjs FILE.glb [...]'); process.exit(2); }
  const { validator, from } = loadValidator();
  if (!validator) { console.error(from); process.exit(2); }
  let failed = 0;
  for (const f of files) {
    const r = await validateGlb(validator, readFileSync(f), path.basename(f));
    const i = r.info || {};
    console.log(`${f}: ${summary(r)} (validator ${r.version}; ${i.animationCount} animation, ${i.totalVertexCount} vertices, ${i.totalTriangleCount} triangles, max ${i.maxInfluences} influences)`);
    for (const m of r.issues) console.log(`  ${m.severity} ${m.code} ${m.pointer}: ${m.message}`);
    if (r.errors > 0) failed += 1;
  }
  process.exit(failed ? 1 : 0);
}
