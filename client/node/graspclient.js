// A small Node.js client for graspd. It loads proto/grasp/v1/grasp.proto at
// run time (@grpc/proto-loader) and talks gRPC with @grpc/grpc-js.
'use strict';

const path = require('node:path');
const grpc = require('@grpc/grpc-js');
const protoLoader = require('@grpc/proto-loader');

const PROTO = path.join(__dirname, '..', '..', 'proto', 'grasp', 'v1', 'grasp.proto');

const definition = protoLoader.loadSync(PROTO, {
  keepCase: false, // lowerCamelCase, as in the proto3 JSON request files
  enums: String,
  longs: Number,
  defaults: true,
  oneofs: true,
});
const grasp = grpc.loadPackageDefinition(definition).grasp.v1;

// Errors carry the gRPC code (number and name) and the server's message.
class GraspError extends Error {
  constructor(err) {
    super(`${grpc.status[err.code]}: ${err.details}`);
    this.code = err.code;
    this.codeName = grpc.status[err.code];
    this.details = err.details;
  }
}

// Only OPTIMAL and ITERATION_LIMIT are forces a robot may apply; every other
// status (CONE_VIOLATED returns forces too) is marked unsafe.
function markSafety(response) {
  response.safe = response.status === 'OPTIMAL' || response.status === 'ITERATION_LIMIT';
  return response;
}

class GraspClient {
  constructor(address = '127.0.0.1:50051', { timeoutMs = 10000, token } = {}) {
    this.stub = new grasp.GraspForceOptimizer(address, grpc.credentials.createInsecure());
    this.timeoutMs = timeoutMs;
    this.token = token;
  }

  metadata(request) {
    const md = new grpc.Metadata();
    if (this.token) md.set('authorization', `Bearer ${this.token}`);
    if (request.grasp && request.grasp.id) md.set('x-grasp-id', request.grasp.id);
    return md;
  }

  deadline() {
    return new Date(Date.now() + this.timeoutMs);
  }

  // Resolves with the SolveResponse (plain object), rejects with GraspError.
  solve(request) {
    return new Promise((resolve, reject) => {
      this.stub.Solve(request, this.metadata(request), { deadline: this.deadline() },
        (err, response) => (err ? reject(new GraspError(err)) : resolve(markSafety(response))));
    });
  }

  // Calls onIteration(iteration) per streamed iterate; resolves with the
  // final SolveResponse.
  streamIterations(request, onIteration) {
    return new Promise((resolve, reject) => {
      const call = this.stub.StreamIterations(request, this.metadata(request),
        { deadline: this.deadline() });
      let result = null;
      call.on('data', (event) => {
        if (event.event === 'iteration') onIteration(event.iteration);
        else result = event.result;
      });
      call.on('error', (err) => reject(new GraspError(err)));
      call.on('end', () => (result ? resolve(markSafety(result)) : reject(new Error('stream ended without a result'))));
    });
  }

  close() {
    this.stub.close();
  }
}

module.exports = { GraspClient, GraspError, grpc, markSafety };
