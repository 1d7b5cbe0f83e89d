// The Khronos glTF-Validator (npm gltf-validator, installed with the report's player in web/) on
// one .glb: prints its report's issue counts and messages as JSON.
//     node tests/python/gltf_validator.js FILE.glb
const fs = require("fs");
const path = require("path");
const validator = require(path.join(__dirname, "..", "..", "web", "node_modules", "gltf-validator"));

validator
  .validateBytes(new Uint8Array(fs.readFileSync(process.argv[2])), { maxIssues: 100 })
  .then((report) => {
    const { numErrors, numWarnings, messages } = report.issues;
    console.log(JSON.stringify({ numErrors, numWarnings, messages: messages.map((m) => `${m.code} ${m.pointer || ""}: ${m.message}`) }));
  })
  .catch((error) => {
    console.error(String(error));
    process.exit(1);
  });
