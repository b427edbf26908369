// Validate glTF/GLB files with the Khronos glTF validator and print one JSON report per file
// (an array, in argument order) on stdout. Exit status: 0 when every file has zero errors, 1 when
// some file has errors, 2 on bad usage or an unreadable file.
// Usage: node tools/gltf/validate.mjs FILE.glb [FILE2.glb ...]
import { readFile } from "node:fs/promises";
import { basename } from "node:path";
import validator from "gltf-validator";

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error("usage: node validate.mjs FILE.glb [FILE2.glb ...]");
  process.exit(2);
}
const reports = [];
for (const file of files) {
  let bytes;
  try {
    bytes = new Uint8Array(await readFile(file));
  } catch (error) {
    console.error(`${file}: ${error.message}`);
    process.exit(2);
  }
  reports.push(await validator.validateBytes(bytes, { uri: basename(file), maxIssues: 100 }));
}
console.log(JSON.stringify(reports, null, 1));
process.exit(reports.every((report) => report.issues.numErrors === 0) ? 0 : 1);
