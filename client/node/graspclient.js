// A Node.js client for graspd. It loads grasp/v1/grasp.proto at run time
// (@grpc/proto-loader) and talks gRPC with @grpc/grpc-js. The installed
// package carries its own copy of the proto (proto/, written by the
// "prepack" script); in the graspd checkout it reads ../../proto.
'use strict';

const fs = require('node:fs');
const path = require('node:path');
const grpc = require('@grpc/grpc-js');
const protoLoader = require('@grpc/proto-loader');

const PROTO_RELATIVE = path.join('grasp', 'v1', 'grasp.proto');
const PACKAGED_PROTO = path.join(__dirname, 'proto', PROTO_RELATIVE);
const CHECKOUT_PROTO = path.join(__dirname, '..', '..', 'proto', PROTO_RELATIVE);
const PROTO = fs.existsSync(PACKAGED_PROTO) ? PACKAGED_PROTO : CHECKOUT_PROTO;

const definition = protoLoader.loadSync(PROTO, {
  keepCase: false, // lowerCamelCase, as in the proto3 JSON request files
  enums: String,
  longs: Number,
  defaults: true,
  oneofs: true,
});
const grasp = grpc.loadPackageDefinition(definition).grasp.v1;

// protobuf's encoder drops fields it does not know, so a typo such as
// options.marginFlor would be solved under the default floor (and a
// misspelt frictionConvention under Coulomb's): requests are checked
// against the proto's fields first, and an unknown one is a TypeError
// naming it (as Python's json_format and graspctl refuse it).
const camel = (name) => name.replace(/_([a-z0-9])/g, (_, c) => c.toUpperCase());

// An enum given by name must be one of its values' names (the encoder
// turns any other string into the UNSPECIFIED default: model 'FRICTIONLES'
// was solved as a soft finger); numbers pass as they are.
function checkEnum(value, typeName, where) {
  if (typeof value !== 'string') return;
  const type = definition[`grasp.v1.${typeName}`];
  if (!type || !type.type || !Array.isArray(type.type.value)) return;
  const names = type.type.value.map((v) => v.name);
  if (!names.includes(value)) {
    throw new TypeError(`${where}: '${value}' is not a ${typeName} (one of ${names.join(', ')})`);
  }
}

function checkFields(value, typeName, where) {
  if (value === null || value === undefined || typeof value !== 'object') return;
  const type = definition[`grasp.v1.${typeName}`];
  if (!type || !type.type || !Array.isArray(type.type.field)) return;
  const fields = type.type.field;
  // Decoded messages carry a key per oneof (proto3 optional fields'
  // synthetic '_tangent', '_marginFloor', ...), which the encoder ignores.
  const oneofs = (type.type.oneofDecl || []).map((o) => o.name);
  for (const [key, v] of Object.entries(value)) {
    if (oneofs.includes(key)) continue;
    // lowerCamelCase only: the encoder drops snake_case keys as well.
    const field = fields.find((f) => camel(f.name) === key);
    if (!field) {
      const spelt = fields.find((f) => camel(f.name) === camel(key));
      if (spelt) throw new TypeError(`${where}: '${key}' must be spelt '${camel(spelt.name)}'`);
      const known = fields.map((f) => camel(f.name)).join(', ');
      throw new TypeError(`${where}: unknown field '${key}' (${typeName} has ${known})`);
    }
    const check = { TYPE_ENUM: checkEnum, TYPE_MESSAGE: checkFields }[field.type];
    if (!check) continue;
    if (field.label === 'LABEL_REPEATED' && Array.isArray(v)) {
      v.forEach((item, i) => check(item, field.typeName, `${where}.${key}[${i}]`));
    } else {
      check(v, field.typeName, `${where}.${key}`);
    }
  }
}

function checkRequest(request, where) {
  if (request === null || typeof request !== 'object') {
    throw new TypeError(`${where} must be a SolveRequest object, not ${request === null ? 'null' : typeof request}`);
  }
  checkFields(request, 'SolveRequest', where);
}

// graspd's item limit per SolveBatch call (graspd --help): solveMany sends
// longer lists in several calls, each also within DEFAULT_BATCH_BYTES
// serialized bytes (graspd's --max-message-bytes is 4 MiB by default).
const DEFAULT_BATCH_LIMIT = 1000;
const DEFAULT_BATCH_BYTES = 4000000;

// Retries of a Solve or SolveBatch that graspd refused at capacity
// (RESOURCE_EXHAUSTED), by gRPC's own retry policy: exponential backoff with
// jitter inside each call's deadline, throttled per server address. graspd marks
// the refusals that would fail again (a batch over --max-batch-items, a
// solve over --max-solve-seconds) "do not retry". As the Python client's.
const DEFAULT_RETRIES = 4;
// A retried call's request is kept until it is answered: room for a batch
// of DEFAULT_BATCH_BYTES (grpc-js's default is 1 MiB per call), and no more
// than graspd's default --max-message-bytes, so that gRPC's own size
// refusal (which graspd cannot mark "do not retry") is never resent.
const RETRY_BUFFER_BYTES = 4 << 20;

function retryOptions(retries) {
  if (!Number.isInteger(retries) || retries < 0 || retries > 4) {
    throw new RangeError(
      `retries must be an integer from 0 to 4 (gRPC makes at most 5 attempts), got ${retries}`);
  }
  if (retries === 0) return { 'grpc.enable_retries': 0 };
  const service = 'grasp.v1.GraspForceOptimizer';
  const config = {
    methodConfig: [{
      name: [{ service, method: 'Solve' }, { service, method: 'SolveBatch' }],
      retryPolicy: {
        maxAttempts: retries + 1,
        initialBackoff: '0.05s',
        maxBackoff: '1s',
        backoffMultiplier: 2,
        retryableStatusCodes: ['RESOURCE_EXHAUSTED'],
      },
    }],
    retryThrottling: { maxTokens: 10, tokenRatio: 0.1 },
  };
  return {
    'grpc.enable_retries': 1,
    'grpc.service_config': JSON.stringify(config),
    'grpc.per_rpc_retry_buffer_size': RETRY_BUFFER_BYTES,
  };
}
// A SolveBatchRequest.requests field's tag and length take at most this many
// bytes besides the item's own.
const ITEM_FRAMING = 6;

// Consecutive requests, at most `limit` of them and `bytes` of their sizes a
// chunk; a request larger than `bytes` goes alone.
function chunks(requests, limit, bytes) {
  const serialize = definition['grasp.v1.SolveRequest'].serialize;
  const out = [];
  let start = 0;
  let size = 0;
  requests.forEach((r, i) => {
    const item = serialize(r).length + ITEM_FRAMING;
    if (i > start && (i - start >= limit || size + item > bytes)) {
      out.push(requests.slice(start, i));
      start = i;
      size = 0;
    }
    size += item;
  });
  if (requests.length > start) out.push(requests.slice(start));
  return out;
}

// The trailer in which graspd returns a refused Solve's answer (a serialized
// SolveResponse without frames, timings or initial values).
const REFUSED_ANSWER_KEY = 'grasp-response-bin';

// Errors carry the gRPC code (number and name) and the server's message; a
// refused solve (INVALID_INPUT, INFEASIBLE_WRENCH, MARGIN_UNREACHABLE, ...)
// also its answer as `solution` (status, message, quality when asked for,
// minMargin, warnings; no forces), else null.
class GraspError extends Error {
  constructor(err) {
    super(`${grpc.status[err.code]}: ${err.details}`);
    this.code = err.code;
    this.codeName = grpc.status[err.code];
    this.details = err.details;
    this.solution = null;
    const trailer = err.metadata && typeof err.metadata.get === 'function'
      ? err.metadata.get(REFUSED_ANSWER_KEY) : [];
    if (trailer.length > 0 && Buffer.isBuffer(trailer[0])) {
      try {
        this.solution = markSafety(definition['grasp.v1.SolveResponse'].deserialize(trailer[0]));
      } catch (_) {
        this.solution = null; // a trailer that does not parse is no answer
      }
    }
  }
}

// Only OPTIMAL and ITERATION_LIMIT are forces a robot may apply; every other
// status (CONE_VIOLATED returns forces too) is marked unsafe.
function markSafety(response) {
  response.safe = response.status === 'OPTIMAL' || response.status === 'ITERATION_LIMIT';
  return response;
}

// Plaintext, or TLS ({ tls: true }, with rootCerts: a PEM Buffer or string
// of the roots to trust; the system's roots when absent).
function credentials({ tls = false, rootCerts } = {}) {
  if (!tls && rootCerts === undefined) return grpc.credentials.createInsecure();
  const roots = rootCerts === undefined || rootCerts === null ? null : Buffer.from(rootCerts);
  return grpc.credentials.createSsl(roots);
}

class GraspClient {
  // options: timeoutMs (deadline of each call, default 10000), token (bearer),
  // tls, rootCerts, batchLimit (items per SolveBatch call, default 1000),
  // batchBytes (serialized bytes per SolveBatch call, default 4 000 000),
  // retries (of a Solve or SolveBatch refused at capacity, 0 to 4, default 4),
  // channelOptions (extra @grpc/grpc-js channel options).
  constructor(address = '127.0.0.1:50051', options = {}) {
    const {
      timeoutMs = 10000, token, batchLimit = DEFAULT_BATCH_LIMIT, batchBytes = DEFAULT_BATCH_BYTES,
      retries = DEFAULT_RETRIES, channelOptions = {},
    } = options;
    if (!Number.isInteger(batchLimit) || batchLimit < 1) {
      throw new RangeError(`batchLimit must be a positive integer, got ${batchLimit}`);
    }
    if (!Number.isInteger(batchBytes) || batchBytes < 1) {
      throw new RangeError(`batchBytes must be a positive integer, got ${batchBytes}`);
    }
    // Answers can be larger than requests (forces, frames): no client cap.
    this.stub = new grasp.GraspForceOptimizer(address, credentials(options),
      { 'grpc.max_receive_message_length': -1, ...retryOptions(retries), ...channelOptions });
    this.timeoutMs = timeoutMs;
    this.token = token;
    this.batchLimit = batchLimit;
    this.batchBytes = batchBytes;
  }

  metadata(request) {
    const md = new grpc.Metadata();
    if (this.token) md.set('authorization', `Bearer ${this.token}`);
    if (request && request.grasp && request.grasp.id) md.set('x-grasp-id', request.grasp.id);
    return md;
  }

  deadline() {
    return new Date(Date.now() + this.timeoutMs);
  }

  unary(method, request, metadataFor) {
    return new Promise((resolve, reject) => {
      this.stub[method](request, this.metadata(metadataFor), { deadline: this.deadline() },
        (err, response) => (err ? reject(new GraspError(err)) : resolve(response)));
    });
  }

  // Resolves with the SolveResponse (plain object), rejects with GraspError.
  async solve(request) {
    checkRequest(request, 'request');
    return markSafety(await this.unary('Solve', request, request));
  }

  // Many SolveRequests, one SolveBatch call per batchLimit of them (and per
  // batchBytes of their serialized sizes; a larger request goes alone). Resolves
  // with a SolveResponse per request, in order, each with its own status
  // and message (refusals are data: INVALID_INPUT, INFEASIBLE_WRENCH,
  // MARGIN_UNREACHABLE carry no forces) and `safe`. Rejects with GraspError
  // only when a call fails (unreachable, authentication, draining, limits).
  async solveMany(requests) {
    if (!Array.isArray(requests)) throw new TypeError('solveMany takes an array of SolveRequests');
    requests.forEach((r, i) => checkRequest(r, `requests[${i}]`));
    const answers = [];
    for (const chunk of chunks(requests, this.batchLimit, this.batchBytes)) {
      const { responses } = await this.unary('SolveBatch', { requests: chunk }, null);
      if (responses.length !== chunk.length) {
        throw new Error(`SolveBatch answered ${responses.length} items for ${chunk.length} requests`);
      }
      for (const r of responses) answers.push(markSafety(r));
    }
    return answers;
  }

  // One SolveStream call, for a controller or a planner walking a
  // trajectory: an async iterable of SolveResponses (with `safe`), one per
  // request, in order, as graspd answers. requests: an iterable or async
  // iterable of SolveRequests, taken as the call goes (a wrench per control
  // tick); graspd warm-starts each from the last answer for the same
  // grasp.id. Statuses are data, as in solveMany. Throws GraspError when
  // the call fails (unreachable, authentication, draining, the deadline).
  // Leaving the loop early cancels the call. options.timeoutMs: the whole
  // call's deadline (default none: the call lasts as long as the requests).
  //   for await (const answer of client.solveStream(ticks())) { ... }
  async *solveStream(requests, { timeoutMs } = {}) {
    if (requests === null || typeof requests !== 'object' ||
        !(Symbol.iterator in requests || Symbol.asyncIterator in requests)) {
      throw new TypeError('solveStream takes an iterable of SolveRequests');
    }
    const callOptions = timeoutMs === undefined ? {} : { deadline: new Date(Date.now() + timeoutMs) };
    const call = this.stub.SolveStream(this.metadata(null), callOptions);
    // After the loop below has ended, a late error (the cancel) has no one
    // to throw to; without a listener Node would raise it.
    call.on('error', () => {});
    let requestError = null;
    // Requests are written as they come, as fast as the call takes them;
    // graspd answers them one at a time.
    (async () => {
      try {
        let index = 0;
        for await (const request of requests) {
          checkRequest(request, `solveStream request ${index++}`);
          if (!call.write(request)) await new Promise((resolve) => call.once('drain', resolve));
        }
        call.end();
      } catch (err) {
        requestError = err;
        call.cancel();
      }
    })();
    try {
      for await (const response of call) yield markSafety(response);
    } catch (err) {
      if (requestError) throw requestError;
      throw err.code !== undefined ? new GraspError(err) : err;
    } finally {
      call.cancel();
    }
    if (requestError) throw requestError;
  }

  // Calls onIteration(iteration) per streamed iterate; resolves with the
  // final SolveResponse.
  streamIterations(request, onIteration) {
    // A bad request rejects, as solve's does (it does not throw).
    try {
      checkRequest(request, 'request');
    } catch (err) {
      return Promise.reject(err);
    }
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

module.exports = {
  GraspClient, GraspError, grpc, markSafety, DEFAULT_BATCH_LIMIT, DEFAULT_BATCH_BYTES,
  DEFAULT_RETRIES, PROTO,
};
