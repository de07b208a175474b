#!/usr/bin/env node
// Test client of the live_bridge, built on what Foxglove itself uses: @foxglove/ws-protocol
// (the WebSocket protocol client) and @foxglove/rosmsg2-serialization (the ROS 2 CDR decoder,
// fed the schema the server advertises). Prints one JSON object on stdout; exit 1 with the
// reason on stderr when a check fails, 2 on bad usage.
//
//   node live_client.mjs stream URL TOPIC --seconds S --nominal-rate HZ [--tolerance F]
//                                         [--settle T] [--all 1]
//       lists the channels, subscribes TOPIC, decodes every message, counts those that arrive
//       in S seconds from T (default 1) seconds after the first, checks that rate within F
//       (default 0.05) of HZ, then unsubscribes and counts what still arrives more than
//       0.5 s later (after_unsubscribe); --all 1 prints every decoded message too
//   node live_client.mjs channels URL [--until TOPIC]... [--until-gone TOPIC]
//       the advertised channels, once each --until TOPIC is among them and the --until-gone
//       one no longer is
//   node live_client.mjs stall URL
//       subscribes every channel, and once the first message came never reads again (a
//       client that fell behind) until it is killed; prints the channels it subscribed
//   node live_client.mjs watch URL NAME VALUE
//       subscribes the updates of parameter NAME and waits for one with the JSON VALUE
//   node live_client.mjs params URL [--get NAME]... [--set NAME=JSON]...
//       gets the named parameters (all with no --get), then sets each --set in turn and
//       reports the values sent back and the error statuses the server published

// CommonJS packages: their default export holds the names
import wsProtocol from "@foxglove/ws-protocol";
import rosmsg from "@foxglove/rosmsg";
import rosmsg2 from "@foxglove/rosmsg2-serialization";
import WebSocket from "ws";

const { FoxgloveClient } = wsProtocol;
const parseMessageDefinition = rosmsg.parse;
const { MessageReader } = rosmsg2;

const TIMEOUT_MS = 20000;
// the foxglove-sdk server speaks foxglove.sdk.v1, this client's version foxglove.websocket.v1
// (the same messages): offer both
const SUBPROTOCOLS = [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"];

function fail(message, code = 1) {
  process.stderr.write(`live_client: ${message}\n`);
  process.exit(code);
}

function parseArgs(argv) {
  const [command, url, ...rest] = argv;
  if (!command || !url) {
    fail("usage: live_client.mjs stream|params URL ...", 2);
  }
  const options = { command, url, positional: [], get: [], set: [], until: [] };
  for (let i = 0; i < rest.length; i++) {
    const arg = rest[i];
    if (arg === "--get" || arg === "--set" || arg === "--until") {
      options[arg.slice(2)].push(rest[++i]);
    } else if (arg.startsWith("--")) {
      const value = rest[++i];
      options[arg.slice(2)] = Number.isNaN(Number(value)) ? value : Number(value);
    } else {
      options.positional.push(arg);
    }
  }
  return options;
}

// resolves when predicate() is true (checked on every event), rejects naming what is missing
function waitFor(client, predicate, what, timeoutMs = TIMEOUT_MS) {
  return new Promise((resolve, reject) => {
    const timer = setTimeout(() => reject(new Error(`timed out waiting for ${what}`)),
      timeoutMs);
    const check = () => {
      const value = predicate();
      if (value) {
        clearTimeout(timer);
        clearInterval(poll);
        resolve(value);
      }
    };
    const poll = setInterval(check, 5);
    check();
  });
}

function connect(url) {
  const socket = new WebSocket(url, SUBPROTOCOLS);
  const client = new FoxgloveClient({ ws: socket });
  const state = { serverInfo: undefined, channels: new Map(), statuses: [], errors: [],
    parameterValues: [] };
  client.on("serverInfo", (info) => { state.serverInfo = info; });
  client.on("advertise", (channels) => {
    for (const channel of channels) state.channels.set(channel.id, channel);
  });
  client.on("unadvertise", (ids) => { for (const id of ids) state.channels.delete(id); });
  client.on("status", (status) => { state.statuses.push(status); });
  client.on("parameterValues", (event) => { state.parameterValues.push(event); });
  client.on("error", (error) => { state.errors.push(String(error?.message ?? error)); });
  return { client, state, socket };
}

function plain(value) {
  // decoded ROS messages hold BigInt (uint64) and typed arrays: make them JSON
  if (typeof value === "bigint") return Number(value);
  if (ArrayBuffer.isView(value)) return Array.from(value);
  if (Array.isArray(value)) return value.map(plain);
  if (value && typeof value === "object") {
    return Object.fromEntries(Object.entries(value).map(([k, v]) => [k, plain(v)]));
  }
  return value;
}

async function stream(options) {
  const [topic] = options.positional;
  const seconds = options.seconds ?? 3;
  const nominal = options["nominal-rate"];
  const tolerance = options.tolerance ?? 0.05;
  const settle = options.settle ?? 1;
  if (!topic || !(nominal > 0)) fail("stream needs TOPIC and --nominal-rate HZ", 2);
  const { client, state } = connect(options.url);
  await waitFor(client, () => state.serverInfo, "the server's serverInfo");
  const channel = await waitFor(client,
    () => [...state.channels.values()].find((c) => c.topic === topic),
    `the channel ${topic} to be advertised`);
  if (channel.encoding !== "cdr" || channel.schemaEncoding !== "ros2msg") {
    fail(`${topic} is ${channel.encoding}/${channel.schemaEncoding}, not cdr/ros2msg`);
  }
  const reader = new MessageReader(parseMessageDefinition(channel.schema, { ros2: true }));
  const received = [];   // [arrival ms, decoded message]
  let afterUnsubscribe = 0;
  let subscription;
  let unsubscribedAt;
  client.on("message", ({ subscriptionId, data }) => {
    if (subscriptionId !== subscription) return;
    const now = performance.now();
    if (unsubscribedAt !== undefined) {
      if (now - unsubscribedAt > 500) afterUnsubscribe += 1;   // not merely in flight
      return;
    }
    received.push([now, reader.readMessage(
      new Uint8Array(data.buffer, data.byteOffset, data.byteLength))]);
  });
  subscription = client.subscribe(channel.id);
  await waitFor(client, () => received.length > 0, `a first message on ${topic}`);
  const start = received[0][0] + settle * 1000;    // past start-up, then the window
  const end = start + seconds * 1000;
  await waitFor(client, () => performance.now() >= end, `${settle + seconds} s of messages`,
    (settle + seconds) * 1000 + TIMEOUT_MS);
  const window = received.filter(([t]) => t >= start && t < end);
  client.unsubscribe(subscription);
  unsubscribedAt = performance.now();
  await waitFor(client, () => performance.now() - unsubscribedAt >= 1500,
    "1.5 s after unsubscribing");
  client.close();
  if (window.length === 0) fail(`no message on ${topic} in the ${seconds} s window`);
  const rate = window.length / seconds;
  const steps = window.map(([, m]) => m.step).filter((s) => s !== undefined).map(Number);
  let stepGaps = 0;
  for (let i = 1; i < steps.length; i++) stepGaps += Math.max(0, steps[i] - steps[i - 1] - 1);
  const result = {
    channels: [...state.channels.values()].map((c) => ({ topic: c.topic,
      encoding: c.encoding, schemaName: c.schemaName, schemaEncoding: c.schemaEncoding })),
    topic, schema: channel.schema, received: window.length, seconds, rate, nominal_rate: nominal,
    step_gaps: stepGaps, after_unsubscribe: afterUnsubscribe,
    first: plain(window[0][1]), last: plain(window[window.length - 1][1]),
    messages: options.all ? window.map(([, m]) => plain(m)) : undefined,
    errors: state.errors,
  };
  process.stdout.write(JSON.stringify(result) + "\n");
  if (Math.abs(rate - nominal) > tolerance * nominal) {
    fail(`rate ${rate.toFixed(2)} Hz on ${topic} is not within ${tolerance * 100} % of the ` +
      `nominal ${nominal.toFixed(2)} Hz`);
  }
}

async function channels(options) {
  const { client, state } = connect(options.url);
  await waitFor(client, () => state.serverInfo, "the server's serverInfo");
  await waitFor(client, () => state.channels.size > 0, "a first advertisement");
  const topics = () => [...state.channels.values()].map((c) => c.topic);
  for (const topic of options.until) {
    await waitFor(client, () => topics().includes(topic), `${topic} to be advertised`);
  }
  if (options["until-gone"]) {
    await waitFor(client, () => !topics().includes(options["until-gone"]),
      `${options["until-gone"]} to be unadvertised`);
  }
  client.close();
  process.stdout.write(JSON.stringify({ channels: topics().sort() }) + "\n");
}

async function stall(options) {
  const { client, state, socket } = connect(options.url);
  let first = false;
  client.on("message", () => { first = true; });
  await waitFor(client, () => state.serverInfo, "the server's serverInfo");
  await waitFor(client, () => state.channels.size > 0, "advertised channels");
  for (const channel of state.channels.values()) client.subscribe(channel.id);
  await waitFor(client, () => first, "a first message");
  socket._socket.pause();         // the kernel buffers fill, then the server's outbox
  process.stdout.write(JSON.stringify({ stalled: [...state.channels.values()].map(
    (c) => c.topic) }) + "\n");
  setInterval(() => {}, 1000);           // until killed
}

async function watch(options) {
  const [name, expected] = options.positional;
  if (!name || expected === undefined) fail("watch needs NAME and a JSON VALUE", 2);
  const value = JSON.parse(expected);
  const { client, state } = connect(options.url);
  await waitFor(client, () => state.serverInfo, "the server's serverInfo");
  client.subscribeParameterUpdates([name]);
  process.stdout.write(JSON.stringify({ watching: name }) + "\n");
  const update = await waitFor(client, () => state.parameterValues.find(
    (e) => e.id === undefined && e.parameters.some(
      (p) => p.name === name && JSON.stringify(p.value) === JSON.stringify(value))),
  `an update of ${name} to ${expected}`);
  client.close();
  process.stdout.write(JSON.stringify({ update: update.parameters }) + "\n");
}

async function params(options) {
  const { client, state } = connect(options.url);
  await waitFor(client, () => state.serverInfo, "the server's serverInfo");
  if (!state.serverInfo.capabilities.includes("parameters")) {
    fail(`the server has no parameters capability (${state.serverInfo.capabilities})`);
  }
  const request = async (send, id, what) => {
    const before = state.statuses.length;
    send(id);
    const answer = await waitFor(client, () => state.parameterValues.find((e) => e.id === id),
      what);
    return { values: Object.fromEntries(answer.parameters.map((p) => [p.name, p.value])),
      types: Object.fromEntries(answer.parameters.map((p) => [p.name, p.type ?? null])),
      statuses: state.statuses.slice(before).map((s) => ({ level: s.level,
        message: s.message })) };
  };
  const result = {
    capabilities: state.serverInfo.capabilities,
    get: await request((id) => client.getParameters(options.get, id), "get-0",
      `the values of ${options.get.join(", ") || "every parameter"}`),
    set: [],
  };
  for (const [i, item] of options.set.entries()) {
    const eq = item.indexOf("=");
    const name = item.slice(0, eq);
    const value = JSON.parse(item.slice(eq + 1));
    result.set.push({ name, value, ...await request(
      (id) => client.setParameters([{ name, value }], id), `set-${i}`,
      `the answer to setting ${name}`) });
  }
  client.close();
  process.stdout.write(JSON.stringify(result) + "\n");
}

const options = parseArgs(process.argv.slice(2));
const commands = { channels, stream, stall, watch, params };
if (!commands[options.command]) fail(`unknown command ${options.command}`, 2);
commands[options.command](options).catch((error) => fail(error.message));
