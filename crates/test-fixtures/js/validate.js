// Validates .glb files with the Khronos glTF validator (npm `gltf-validator`) and prints
// one JSON line per file: its path and the report's issue counts and messages.
// Usage: node validate.js FILE... (NODE_PATH must reach gltf-validator).
const fs = require('fs');
const validator = require('gltf-validator');

(async () => {
  let failed = false;
  for (const file of process.argv.slice(2)) {
    const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)), {
      maxIssues: 100,
    });
    const i = report.issues;
    console.log(JSON.stringify({
      file,
      errors: i.numErrors,
      warnings: i.numWarnings,
      infos: i.numInfos,
      hints: i.numHints,
      messages: i.messages.map((m) => `${m.severity} ${m.code} ${m.pointer || ''}: ${m.message}`),
    }));
    failed = failed || i.numErrors > 0;
  }
  process.exit(failed ? 1 : 0);
})().catch((e) => {
  console.error(`validator: ${e}`);
  process.exit(2);
});
