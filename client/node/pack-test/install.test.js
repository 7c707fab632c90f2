// The package as a user installs it: `npm pack` in the checkout, the tarball
// installed into a temporary project (its dependencies from the npm
// registry), required from there and used against a real graspd.
'use strict';

const assert = require('node:assert/strict');
const { execFileSync } = require('node:child_process');
const fs = require('node:fs');
const os = require('node:os');
const path = require('node:path');
const { test, before, after } = require('node:test');
const { available, startGraspd } = require('../support/graspd');

const PACKAGE = path.join(__dirname, '..');
const CHECKOUT_PROTO = path.join(PACKAGE, '..', '..', 'proto', 'grasp', 'v1', 'grasp.proto');
const npm = process.env.NPM || 'npm';
let server = null;
let project = null;
let tarball = null;

// Run from the temporary project: require('graspclient') resolves to the
// installed copy, and the checkout is nowhere on the way.
const USE = `
'use strict';
const { GraspClient, PROTO, DEFAULT_BATCH_LIMIT } = require('graspclient');
const request = JSON.parse(require('node:fs').readFileSync(process.argv[3], 'utf8'));
(async () => {
  const client = new GraspClient(process.argv[2]);
  const answer = await client.solve(request);
  let many = null;
  try {
    many = (await client.solveMany([request, request])).map((a) => [a.status, a.safe]);
  } catch (err) {
    many = err.codeName;
  }
  client.close();
  console.log(JSON.stringify({ proto: PROTO, resolved: require.resolve('graspclient'),
    batchLimit: DEFAULT_BATCH_LIMIT, status: answer.status, safe: answer.safe,
    normals: answer.forces.map((f) => f.normal), many }));
})().catch((err) => { console.error(err.message); process.exit(1); });
`;

before(async () => {
  if (!available) return;
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'graspclient-npm-'));
  const packed = JSON.parse(execFileSync(npm, ['pack', '--json', '--pack-destination', dir],
    { cwd: PACKAGE, encoding: 'utf8' }));
  tarball = { path: path.join(dir, packed[0].filename), files: packed[0].files.map((f) => f.path) };
  project = path.join(dir, 'planner');
  fs.mkdirSync(project);
  fs.writeFileSync(path.join(project, 'package.json'),
    JSON.stringify({ name: 'planner', version: '1.0.0', private: true }));
  execFileSync(npm, ['install', '--no-audit', '--no-fund', '--loglevel=error', tarball.path],
    { cwd: project, stdio: 'inherit' });
  fs.writeFileSync(path.join(project, 'use.js'), USE);
  server = await startGraspd();
});

after(async () => {
  if (server) await server.stop();
});

test('the tarball carries the client and the proto, and the checkout keeps no copy', { skip: !available }, () => {
  assert.ok(tarball.files.includes('graspclient.js'), tarball.files);
  assert.ok(tarball.files.includes('proto/grasp/v1/grasp.proto'), tarball.files);
  assert.ok(tarball.files.includes('package.json'), tarball.files);
  assert.ok(!tarball.files.some((f) => f.startsWith('test/') || f.startsWith('node_modules/')));
  const installed = path.join(project, 'node_modules', 'graspclient', 'proto', 'grasp', 'v1', 'grasp.proto');
  assert.equal(fs.readFileSync(installed, 'utf8'), fs.readFileSync(CHECKOUT_PROTO, 'utf8'));
  assert.ok(!fs.existsSync(path.join(PACKAGE, 'proto')), 'postpack removes the copy');
  const lock = JSON.parse(fs.readFileSync(path.join(project, 'package-lock.json'), 'utf8'));
  assert.equal(lock.packages['node_modules/graspclient'].version,
    JSON.parse(fs.readFileSync(path.join(PACKAGE, 'package.json'), 'utf8')).version);
});

test('the installed package solves against graspd from outside the checkout', { skip: !available }, () => {
  const request = path.join(PACKAGE, '..', '..', 'tests', 'data', 'paper_gravity_margin0.json');
  const out = JSON.parse(execFileSync(process.execPath, ['use.js', server.address, request],
    { cwd: project, encoding: 'utf8' }));
  assert.ok(out.resolved.startsWith(fs.realpathSync(project)), out.resolved);
  assert.ok(out.proto.startsWith(fs.realpathSync(project)), out.proto);
  assert.equal(out.status, 'OPTIMAL');
  assert.equal(out.safe, true);
  assert.equal(out.normals.length, 4);
  assert.equal(out.batchLimit, 1000);
  // SolveBatch: two items, or UNIMPLEMENTED from a graspd without it.
  if (out.many !== 'UNIMPLEMENTED') assert.deepEqual(out.many, [['OPTIMAL', true], ['OPTIMAL', true]]);
});
