#!/usr/bin/env node
// npm pack's hooks: "prepack" copies the checkout's proto/grasp/v1/grasp.proto
// into the package (proto/), so that the installed package needs no checkout;
// "postpack" removes the copy again, so that the checkout reads ../../proto.
//   node scripts/proto.js copy | remove
'use strict';

const fs = require('node:fs');
const path = require('node:path');

const here = path.join(__dirname, '..');
const source = path.join(here, '..', '..', 'proto', 'grasp', 'v1', 'grasp.proto');
const target = path.join(here, 'proto', 'grasp', 'v1', 'grasp.proto');

if (process.argv[2] === 'copy') {
  fs.mkdirSync(path.dirname(target), { recursive: true });
  fs.copyFileSync(source, target);
} else if (process.argv[2] === 'remove') {
  fs.rmSync(path.join(here, 'proto'), { recursive: true, force: true });
} else {
  console.error('usage: node scripts/proto.js copy | remove');
  process.exit(2);
}
