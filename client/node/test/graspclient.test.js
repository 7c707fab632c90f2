// node --test against a real graspd (GRASPD_BINARY).
'use strict';

const assert = require('node:assert/strict');
const { execFileSync } = require('node:child_process');
const fs = require('node:fs');
const os = require('node:os');
const path = require('node:path');
const { test, before, after } = require('node:test');
const { GraspClient, grpc, PROTO } = require('../graspclient');
const { available, startGraspd, skipIfUnimplemented } = require('../support/graspd');

const DATA = path.join(__dirname, '..', '..', '..', 'tests', 'data');
const binary = available;
let server = null;
let address = null;

function load(name) {
  return JSON.parse(fs.readFileSync(path.join(DATA, name), 'utf8'));
}

before(async () => {
  if (!available) return;
  server = await startGraspd();
  address = server.address;
});

after(async () => {
  if (server) await server.stop();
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

// A box grasp: k soft fingers on its faces (inward normals), Coulomb friction.
function boxRequest(positions, normals, force, options = {}) {
  const v = ([x, y, z]) => ({ x, y, z });
  return {
    grasp: {
      contacts: positions.map((p, i) => ({
        position: v(p), normal: v(normals[i]), model: 'SOFT_FINGER', friction: 0.5, torsionalFriction: 1,
      })),
    },
    wrench: { force: v(force), torque: v([0, 0, 0]) },
    options,
  };
}

test('solveMany: statuses are data, in order, like Solve one by one', { skip: !binary }, async (t) => {
  const client = new GraspClient(address, { batchLimit: 2 });
  const options = { marginFloor: 0.3, coldStart: true, reportQuality: true };
  const paper = load('paper_gravity_margin0.json');
  paper.options = { ...options, frictionConvention: 'PAPER' };
  const bad = load('paper_gravity_margin0.json');
  bad.grasp.contacts[2].friction = -1;
  bad.options = options;
  // Three fingers under the box cannot hold a load pulling it upwards.
  const below = boxRequest([[10, 0, -20], [-10, 10, -20], [-10, -10, -20]],
    [[0, 0, 1], [0, 0, 1], [0, 0, 1]], [0, 0, 5], options);
  // A side grasp: whatever its status, it must be Solve's.
  const side = boxRequest([[40, 0, 0], [-40, 0, 0], [0, 30, 0]],
    [[-1, 0, 0], [1, 0, 0], [0, -1, 0]], [0, 0, -5], options);
  const requests = [paper, bad, below, side, paper];
  const answers = await skipIfUnimplemented(t, 'SolveBatch', () => client.solveMany(requests));
  if (answers === undefined) return client.close();
  assert.equal(answers.length, requests.length);
  assert.equal(answers[0].status, 'OPTIMAL');
  assert.equal(answers[0].safe, true);
  assert.equal(answers[1].status, 'INVALID_INPUT');
  assert.match(answers[1].message, /contact 2: friction/);
  assert.equal(answers[2].safe, false);
  assert.ok(answers[2].quality.maxMargin < 0);
  // Each quality says whether a dual proof certifies it to 1e-4.
  assert.equal(answers[0].quality.certified, true);
  assert.equal(typeof answers[2].quality.certified, 'boolean');
  for (const [i, request] of requests.entries()) {
    let one = null;
    try {
      one = await client.solve(request);
    } catch (err) {
      assert.ok(err.details.includes(answers[i].message), `${i}: ${err.details}`);
      assert.equal(answers[i].safe, false);
      assert.equal(answers[i].forces.length, 0);
      // The refused answer itself comes with the error (graspd's trailer).
      assert.ok(err.solution, `${i}: no solution on the error`);
      assert.equal(err.solution.status, answers[i].status);
      assert.equal(err.solution.safe, false);
      assert.deepEqual(err.solution.quality, answers[i].quality);
      continue;
    }
    assert.equal(answers[i].status, one.status);
    assert.deepEqual(answers[i].forces.map((f) => f.normal), one.forces.map((f) => f.normal));
  }
  client.close();
});

test('solveStream: answers in order, statuses as data, warm starts along a trajectory', { skip: !binary }, async () => {
  const client = new GraspClient(address);
  const options = { reportQuality: true };
  const paper = load('paper_gravity_margin0.json');
  const below = boxRequest([[10, 0, -20], [-10, 10, -20], [-10, -10, -20]],
    [[0, 0, 1], [0, 0, 1], [0, 0, 1]], [0, 0, 5], options);
  const requests = [paper, below, paper];
  const streamed = [];
  for await (const answer of client.solveStream(requests)) streamed.push(answer);
  const many = await client.solveMany(requests);
  assert.deepEqual(streamed.map((a) => a.status), many.map((a) => a.status));
  assert.deepEqual(streamed.map((a) => a.safe), [true, false, true]);
  assert.ok(streamed[1].quality.maxMargin < 0);

  // A trajectory from an async generator: one grasp id, a wrench per tick.
  async function* ticks() {
    for (let t = 0; t < 10; t++) {
      const tick = load('paper_gravity_margin0.json');
      tick.grasp.id = 'node-stream-trajectory';
      tick.wrench.force.z *= 1 + 0.002 * t;
      yield tick;
    }
  }
  const warm = [];
  for await (const answer of client.solveStream(ticks())) warm.push(answer.warmStarted);
  assert.deepEqual(warm, [false, true, true, true, true, true, true, true, true, true]);
  client.close();
});

test('solveStream: leaving early cancels the call, failures are GraspErrors', { skip: !binary }, async () => {
  const client = new GraspClient(address);
  function* endless() {
    for (;;) yield load('paper_gravity_margin0.json');
  }
  let answered = 0;
  for await (const answer of client.solveStream(endless())) {
    assert.equal(answer.status, 'OPTIMAL');
    if (++answered === 3) break;
  }
  assert.equal(answered, 3);
  // The connection still serves.
  assert.equal((await client.solve(load('paper_gravity_margin0.json'))).status, 'OPTIMAL');
  client.close();
  await assert.rejects(async () => {
    for await (const _ of new GraspClient('127.0.0.1:1').solveStream([{}], { timeoutMs: 2000 })) {
      // nothing is answered
    }
  }, (err) => err.code === grpc.status.UNAVAILABLE || err.code === grpc.status.DEADLINE_EXCEEDED);
  await assert.rejects(async () => {
    for await (const _ of client.solveStream(null)) { /* nothing */ }
  }, TypeError);
});

test('solveMany validates its arguments and its batch limit', async () => {
  assert.throws(() => new GraspClient('127.0.0.1:1', { batchLimit: 0 }), /batchLimit/);
  assert.throws(() => new GraspClient('127.0.0.1:1', { batchLimit: 2.5 }), /batchLimit/);
  const client = new GraspClient('127.0.0.1:1', { timeoutMs: 2000 });
  await assert.rejects(client.solveMany({ requests: [] }), TypeError);
  assert.deepEqual(await client.solveMany([]), []); // no call for nothing
  await assert.rejects(client.solveMany([load('paper_gravity_margin0.json')]),
    (err) => err.code === grpc.status.UNAVAILABLE);
  client.close();
});

// solveMany splits by bytes too (it used to split by count only, and a
// batch over graspd's --max-message-bytes was refused whole).
test('solveMany keeps each SolveBatch call within batchBytes', { skip: !binary }, async (t) => {
  const small = await startGraspd(['--max-message-bytes=65536']);
  t.after(() => small.stop());
  const request = load('paper_gravity_margin0.json');
  const requests = Array.from({ length: 200 }, (_, i) => ({
    ...request, grasp: { ...request.grasp, id: `bytes-${i}` },
  }));
  const whole = new GraspClient(small.address);
  await assert.rejects(whole.solveMany(requests),
    (err) => err.code === grpc.status.RESOURCE_EXHAUSTED);
  whole.close();
  const split = new GraspClient(small.address, { batchBytes: 60000 });
  const answers = await split.solveMany(requests);
  assert.deepEqual(answers.map((a) => a.graspId), requests.map((r) => r.grasp.id));
  assert.ok(answers.every((a) => a.status === 'OPTIMAL'));
  assert.throws(() => new GraspClient('127.0.0.1:1', { batchBytes: 0 }), /batchBytes/);
  split.close();
});

// protobuf's encoder drops unknown fields: a misspelt option used to be
// solved under the default (marginFlor: the default floor).
test('an unknown field is a TypeError naming it, before any call', async () => {
  const client = new GraspClient('127.0.0.1:1', { timeoutMs: 2000 });
  const request = load('paper_gravity_margin0.json');
  const typo = { ...request, options: { ...request.options, marginFlor: 0.3 } };
  await assert.rejects(client.solve(typo), (err) => err instanceof TypeError &&
    /request\.options: unknown field 'marginFlor' \(SolveOptions has .*marginFloor/.test(err.message));
  const contact = { ...request.grasp.contacts[1], frition: 0.5 };
  const bad = { ...request, grasp: { ...request.grasp, contacts: [request.grasp.contacts[0], contact] } };
  await assert.rejects(client.solveMany([request, bad]), (err) => err instanceof TypeError &&
    /requests\[1\]\.grasp\.contacts\[1\]: unknown field 'frition'/.test(err.message));
  await assert.rejects(client.solveMany([request, null]), /requests\[1\] must be a SolveRequest/);
  // A misspelt enum name was encoded as the UNSPECIFIED default.
  const frictionless = { ...request.grasp.contacts[0], model: 'FRICTIONLES' };
  const enumTypo = { ...request, grasp: { ...request.grasp, contacts: [frictionless] } };
  await assert.rejects(client.solve(enumTypo),
    /request\.grasp\.contacts\[0\]\.model: 'FRICTIONLES' is not a ContactModel \(one of .*FRICTIONLESS/);
  await assert.rejects(client.solve({ ...request, options: { frictionConvention: 'PAPPER' } }),
    /'PAPPER' is not a FrictionConvention/);
  // What the client's own decoder gives back (with its oneof keys) passes.
  const T = require('@grpc/proto-loader').loadSync(PROTO, {
    keepCase: false, enums: String, longs: Number, defaults: true, oneofs: true,
  })['grasp.v1.SolveRequest'];
  const decoded = T.deserialize(T.serialize({ ...request, options: { marginFloor: 0.2 } }));
  assert.ok('_marginFloor' in decoded.options);
  await assert.rejects(client.solve(decoded), (err) => err.code === grpc.status.UNAVAILABLE);
  // snake_case is dropped by the encoder too: named with its spelling.
  const snake = { ...request, options: { margin_floor: 0.3 } };
  await assert.rejects(client.solve(snake), /request\.options: 'margin_floor' must be spelt 'marginFloor'/);
  await assert.rejects(client.streamIterations(typo, () => {}), /unknown field 'marginFlor'/);
  const stream = client.solveStream([typo]);
  await assert.rejects(stream.next(), /solveStream request 0\.options: unknown field 'marginFlor'/);
  client.close();
});

test('TLS: rootCerts trusts graspd\'s certificate; plaintext does not get through', { skip: !binary }, async () => {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'graspd-tls-'));
  const key = path.join(dir, 'tls.key');
  const cert = path.join(dir, 'tls.crt');
  execFileSync('openssl', ['req', '-x509', '-newkey', 'rsa:2048', '-nodes', '-days', '1',
    '-subj', '/CN=localhost', '-addext', 'subjectAltName=DNS:localhost',
    '-keyout', key, '-out', cert], { stdio: 'ignore' });
  const tls = await startGraspd([`--tls-cert=${cert}`, `--tls-key=${key}`]);
  const request = load('paper_gravity_margin0.json');
  try {
    const secure = new GraspClient(`localhost:${tls.port}`,
      { tls: true, rootCerts: fs.readFileSync(cert) });
    const answer = await secure.solve(request);
    assert.equal(answer.status, 'OPTIMAL');
    assert.equal(answer.safe, true);
    secure.close();
    const plain = new GraspClient(`localhost:${tls.port}`, { timeoutMs: 3000 });
    await assert.rejects(plain.solve(request), (err) => err.code === grpc.status.UNAVAILABLE);
    plain.close();
  } finally {
    await tls.stop();
  }
});
