// A real graspd (GRASPD_BINARY) on an ephemeral loopback port, for node --test.
'use strict';

const assert = require('node:assert/strict');
const { spawn } = require('node:child_process');
const fs = require('node:fs');
const os = require('node:os');
const path = require('node:path');

const binary = process.env.GRASPD_BINARY;
const available = Boolean(binary && fs.existsSync(binary));

// Resolves with { address, port, metricsPort, stop }; stop() sends SIGTERM
// and expects exit 0. Metrics are off unless flags give --metrics-listen.
async function startGraspd(flags = []) {
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'graspd-node-'));
  const ready = path.join(dir, 'ready.json');
  const metrics = flags.some((f) => f.startsWith('--metrics-listen')) ? [] : ['--metrics-listen=off'];
  const server = spawn(binary, ['--listen=127.0.0.1:0', ...metrics,
    `--ready-file=${ready}`, ...flags], { stdio: 'ignore' });
  const deadline = Date.now() + 20000;
  while (!fs.existsSync(ready)) {
    if (Date.now() > deadline || server.exitCode !== null) throw new Error('graspd did not start');
    await new Promise((r) => setTimeout(r, 20));
  }
  const ports = JSON.parse(fs.readFileSync(ready, 'utf8'));
  const port = ports.grpc_port;
  return {
    port,
    metricsPort: ports.metrics_port,
    address: `127.0.0.1:${port}`,
    async stop() {
      const exited = new Promise((r) => server.on('exit', (code) => r(code)));
      server.kill('SIGTERM');
      assert.equal(await exited, 0);
    },
  };
}

// Runs fn(); skips the test t when graspd answers the RPC with UNIMPLEMENTED.
async function skipIfUnimplemented(t, rpc, fn, unimplementedCode = 12) {
  try {
    return await fn();
  } catch (err) {
    if (err.code === unimplementedCode) {
      t.skip(`this graspd answers ${rpc} with UNIMPLEMENTED`);
      return undefined;
    }
    throw err;
  }
}

module.exports = { available, startGraspd, skipIfUnimplemented };
