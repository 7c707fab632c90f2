#!/usr/bin/env node
// Solves the paper's gravity case with graspd and streams its iterations.
//   node client/node/solve.js [--server 127.0.0.1:50051] [--request FILE.json]
'use strict';

const fs = require('node:fs');
const path = require('node:path');
const { GraspClient } = require('./graspclient');

function arg(name, fallback) {
  const i = process.argv.indexOf(name);
  return i > 0 && i + 1 < process.argv.length ? process.argv[i + 1] : fallback;
}

async function main() {
  const server = arg('--server', '127.0.0.1:50051');
  const file = arg('--request',
    path.join(__dirname, '..', '..', 'tests', 'data', 'paper_gravity_margin0.json'));
  const request = JSON.parse(fs.readFileSync(file, 'utf8'));
  const client = new GraspClient(server);
  try {
    const answer = await client.solve(request);
    console.log(`status ${answer.status}, ${answer.initial.iterations} initial iterations, ` +
      `${answer.iterations} Newton iterations, min margin ${answer.minMargin.toFixed(4)}`);
    console.log('normal forces', answer.forces.map((f) => f.normal.toFixed(4)).join(' '));
    for (const w of answer.warnings) console.error(`solve.js: warning: ${w}`);
    if (!answer.safe) process.exitCode = 3;

    request.options = { ...request.options, method: 'GRADIENT_FLOW', coldStart: true, traceEvery: 50 };
    const result = await client.streamIterations(request, (it) => {
      console.log(`${it.phase.padEnd(8)} ${String(it.index).padStart(4)}  f3=[${
        it.forces.map((f) => f.normal.toFixed(3)).join(' ')}]  cost=${it.cost.toFixed(3)}`);
    });
    // The paper's literal flow from this start leaves a cone: shown as unsafe.
    console.log(`flow: ${result.status}${result.safe ? '' : ' (UNSAFE: ' + result.message + ')'}, ` +
      `cost ${result.cost.toFixed(4)}`);
  } finally {
    client.close();
  }
}

main().catch((err) => {
  console.error(`solve.js: ${err.message}`);
  process.exit(1);
});
