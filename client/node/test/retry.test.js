// Retries of calls refused at capacity, against a stand-in that refuses on
// cue (graspd's own capacity refusals depend on timing), and graspd's "do
// not retry" mark on a refusal that would fail again (a real graspd).
'use strict';

const assert = require('node:assert/strict');
const fs = require('node:fs');
const path = require('node:path');
const { test } = require('node:test');
const protoLoader = require('@grpc/proto-loader');
const { GraspClient, grpc, PROTO } = require('../graspclient');
const { available, startGraspd } = require('../support/graspd');

const service = grpc.loadPackageDefinition(protoLoader.loadSync(PROTO, { keepCase: false }))
  .grasp.v1.GraspForceOptimizer.service;
const request = JSON.parse(fs.readFileSync(
  path.join(__dirname, '..', '..', '..', 'tests', 'data', 'paper_gravity_margin0.json'), 'utf8'));

// Solve and SolveBatch refused RESOURCE_EXHAUSTED `refusals` times (marked
// "do not retry" when `final`), then answered OPTIMAL; attempts counted.
async function refusing(refusals, final = false) {
  const attempts = { Solve: 0, SolveBatch: 0 };
  const answer = (rpc, reply) => (call, callback) => {
    attempts[rpc] += 1;
    if (attempts[rpc] > refusals) return callback(null, reply(call.request));
    const metadata = new grpc.Metadata();
    if (final) metadata.set('grpc-retry-pushback-ms', '-1');
    return callback({ code: grpc.status.RESOURCE_EXHAUSTED, details: 'server at capacity', metadata });
  };
  const solved = { status: 'OPTIMAL', cost: 1 };
  const server = new grpc.Server();
  server.addService(service, {
    solve: answer('Solve', () => solved),
    solveBatch: answer('SolveBatch', (r) => ({ responses: r.requests.map(() => solved) })),
  });
  const port = await new Promise((resolve, reject) => server.bindAsync('127.0.0.1:0',
    grpc.ServerCredentials.createInsecure(), (err, p) => (err ? reject(err) : resolve(p))));
  return { address: `127.0.0.1:${port}`, attempts, stop: () => server.forceShutdown() };
}

// fn(client, attempts) against a stand-in refusing `refusals` times; both
// are closed after.
async function against(refusals, final, options, fn) {
  const s = await refusing(refusals, final);
  const client = new GraspClient(s.address, options);
  try {
    await fn(client, s.attempts);
  } finally {
    client.close();
    s.stop();
  }
}

const atCapacity = (err) => err.code === grpc.status.RESOURCE_EXHAUSTED;

test('a Solve refused at capacity is sent again until answered', async () => {
  await against(2, false, {}, async (client, attempts) => {
    assert.equal((await client.solve(request)).status, 'OPTIMAL');
    assert.equal(attempts.Solve, 3);
  });
});

test('a SolveBatch refused at capacity is sent again; five attempts at most', async () => {
  await against(3, false, {}, async (client, attempts) => {
    const answers = await client.solveMany([request, request]);
    assert.deepEqual(answers.map((a) => a.status), ['OPTIMAL', 'OPTIMAL']);
    assert.equal(attempts.SolveBatch, 4);
  });
  await against(100, false, {}, async (client, attempts) => {
    await assert.rejects(client.solve(request), atCapacity);
    assert.equal(attempts.Solve, 5);
  });
});

test('retries: 0 surfaces the refusal; a refusal marked final is not sent again', async () => {
  for (const [final, options] of [[false, { retries: 0 }], [true, {}]]) {
    await against(1, final, options, async (client, attempts) => {
      await assert.rejects(client.solve(request), atCapacity);
      assert.equal(attempts.Solve, 1);
    });
  }
  for (const retries of [-1, 5, 1.5, '2']) {
    assert.throws(() => new GraspClient('127.0.0.1:1', { retries }),
      /retries must be an integer from 0 to 4/);
  }
});

test('graspd\'s refusal of a batch over --max-batch-items is sent once', { skip: !available }, async () => {
  const server = await startGraspd(['--max-batch-items=1', '--metrics-listen=127.0.0.1:0']);
  const client = new GraspClient(server.address, { batchLimit: 2 });
  try {
    await assert.rejects(client.solveMany([request, request]),
      (err) => err.code === grpc.status.RESOURCE_EXHAUSTED && /--max-batch-items/.test(err.details));
    const metrics = await (await fetch(`http://127.0.0.1:${server.metricsPort}/metrics`)).text();
    assert.match(metrics,
      /graspd_requests_total\{code="RESOURCE_EXHAUSTED",rpc="SolveBatch"\} 1\n/);
  } finally {
    client.close();
    await server.stop();
  }
});
