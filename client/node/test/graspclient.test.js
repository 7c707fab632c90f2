// node --test against a real graspd (GRASPD_BINARY).
'use strict';

const assert = require('node:assert/strict');
const { spawn } = require('node:child_process');
const fs = require('node:fs');
const os = require('node:os');
const path = require('node:path');
const { test, before, after } = require('node:test');
const { GraspClient, grpc } = require('../graspclient');

const DATA = path.join(__dirname, '..', '..', '..', 'tests', 'data');
const binary = process.env.GRASPD_BINARY;
let server = null;
let address = null;

function load(name) {
  return JSON.parse(fs.readFileSync(path.join(DATA, name), 'utf8'));
}

before(async () => {
  if (!binary || !fs.existsSync(binary)) return;
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'graspd-node-'));
  const ready = path.join(dir, 'ready.json');
  server = spawn(binary, ['--listen=127.0.0.1:0', '--metrics-listen=off', `--ready-file=${ready}`],
    { stdio: 'ignore' });
  const deadline = Date.now() + 20000;
  while (!fs.existsSync(ready)) {
    if (Date.now() > deadline) throw new Error('graspd did not start');
    await new Promise((r) => setTimeout(r, 20));
  }
  address = `127.0.0.1:${JSON.parse(fs.readFileSync(ready, 'utf8')).grpc_port}`;
});

after(async () => {
  if (!server) return;
  const exited = new Promise((r) => server.on('exit', (code) => r(code)));
  server.kill('SIGTERM');
  assert.equal(await exited, 0);
});

test('solves the paper case like the C++ core', { skip: !binary }, async () => {
  const client = new GraspClient(address);
  const request = load('paper_gravity_margin0.json');
  request.options.coldStart = true;
  const answer = await client.solve(request);
  assert.equal(answer.status, 'OPTIMAL');
  assert.equal(answer.safe, true);
  assert.equal(answer.frictionConvention, 'PAPER');
  assert.equal(answer.initial.iterations, 65);
  assert.equal(answer.initial.initializer, 'PAPER_ITERATION');
  assert.equal(answer.forces.length, 4);
  assert.ok(Math.abs(answer.initial.forces[0].normal - 5.4983) < 1e-3);
  assert.ok(answer.minMargin > 0);
  client.close();
});

test('streams the 65 initial iterations, then the flow, then the result', { skip: !binary }, async () => {
  const client = new GraspClient(address);
  const request = load('paper_gravity_margin0.json');
  request.options = { ...request.options, method: 'GRADIENT_FLOW', coldStart: true };
  const phases = { INITIAL: 0, OPTIMIZE: 0 };
  const result = await client.streamIterations(request, (it) => { phases[it.phase] += 1; });
  assert.deepEqual(phases, { INITIAL: 65, OPTIMIZE: 300 });
  assert.equal(result.iterations, 300);
  // The literal flow from the 0-margin start leaves a cone: not an answer.
  assert.equal(result.status, 'CONE_VIOLATED');
  assert.equal(result.safe, false);
  client.close();
});

test('errors carry the gRPC code and the message', { skip: !binary }, async () => {
  const client = new GraspClient(address);
  const request = load('paper_gravity_margin0.json');
  request.grasp.contacts[2].friction = -1;
  await assert.rejects(client.solve(request), (err) => {
    assert.equal(err.code, grpc.status.INVALID_ARGUMENT);
    assert.match(err.details, /contact 2: friction/);
    return true;
  });
  client.close();
});
