// Validate glTF/GLB files with the official Khronos validator; prints one JSON report per file.
// Usage: node validate.mjs FILE...
import fs from "node:fs/promises";
import path from "node:path";
import validator from "gltf-validator";

const reports = [];
for (const file of process.argv.slice(2)) {
  const data = new Uint8Array(await fs.readFile(file));
  const report = await validator.validateBytes(data, {
    uri: file,
    maxIssues: 200,
    externalResourceFunction: (uri) =>
      fs.readFile(path.resolve(path.dirname(file), decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
  });
  reports.push(report);
}
process.stdout.write(JSON.stringify(reports));
