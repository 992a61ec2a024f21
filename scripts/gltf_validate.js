#!/usr/bin/env node
// Validates glTF files with the Khronos glTF validator (npm package gltf-validator), for
// scripts/check_gltf.sh:
//
//     GLTF_TOOLS=target/gltf-tools node scripts/gltf_validate.js FILE...
//
// The validator is loaded from $GLTF_TOOLS/node_modules (default target/gltf-tools, relative to
// the working directory), falling back to Node's usual module resolution. Prints, per file, the
// counts of errors, warnings, infos and hints and every message (severity, code, JSON pointer,
// text). Exits with 1 if any file has an error (or cannot be read or validated), else 0.
'use strict';

const fs = require('fs');
const path = require('path');

function loadValidator() {
  const tools = path.resolve(process.env.GLTF_TOOLS || path.join('target', 'gltf-tools'));
  try {
    return require(path.join(tools, 'node_modules', 'gltf-validator'));
  } catch (e) {
    return require('gltf-validator');
  }
}

const SEVERITY = ['error', 'warning', 'info', 'hint'];

async function validate(validator, file) {
  const bytes = new Uint8Array(fs.readFileSync(file));
  const report = await validator.validateBytes(bytes, {
    uri: path.basename(file),
    maxIssues: 0, // no limit
    // A .glb written by layermesh is self-contained: any external reference is a failure.
    externalResourceFunction: (uri) => Promise.reject(new Error(`external resource ${uri}`)),
  });
  const issues = report.issues;
  console.log(
    `${file}: validator ${report.validatorVersion}: numErrors=${issues.numErrors} ` +
      `numWarnings=${issues.numWarnings} numInfos=${issues.numInfos} numHints=${issues.numHints}` +
      (issues.truncated ? ' (truncated)' : ''),
  );
  for (const m of issues.messages) {
    const where = m.pointer !== undefined ? ` at ${m.pointer}` : m.offset !== undefined ? ` at byte ${m.offset}` : '';
    console.log(`  ${SEVERITY[m.severity] || m.severity}: ${m.code}${where}: ${m.message}`);
  }
  return issues.numErrors;
}

async function main() {
  const files = process.argv.slice(2);
  if (files.length === 0) {
    console.error('usage: node scripts/gltf_validate.js FILE...');
    process.exit(2);
  }
  const validator = loadValidator();
  let failed = 0;
  for (const file of files) {
    try {
      if ((await validate(validator, file)) > 0) failed++;
    } catch (e) {
      console.log(`${file}: cannot validate: ${e && e.message ? e.message : e}`);
      failed++;
    }
  }
  process.exit(failed > 0 ? 1 : 0);
}

main();
