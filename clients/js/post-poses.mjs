// Posts a swinging elbow to a channel, for a viewer watching it:
//   node --experimental-websocket clients/js/post-poses.mjs http://127.0.0.1:8080 RIG_ID demo
// then open http://127.0.0.1:8080/viewer?rig=RIG_ID&channel=demo
// (Node 22 and later have WebSocket without the flag.)
const [base = 'http://127.0.0.1:8080', rig, channel = 'demo', joint = 'elbow'] = process.argv.slice(2);
if (!rig) throw new Error('usage: post-poses.mjs URL RIG_ID [CHANNEL] [JOINT]');
const ws = new WebSocket(`${base.replace(/^http/, 'ws')}/v1/rigs/${rig}/stream?channel=${channel}&echo=false`, ['skinwire.v1']);
ws.onmessage = (e) => typeof e.data === 'string' && console.log(e.data.slice(0, 200));
ws.onopen = () => {
  let seq = 0;
  setInterval(() => {
    const a = Math.sin(Date.now() / 500) * Math.PI * 0.5; // ±90° about x
    const pose = { joints: { [joint]: { delta_rotation: [Math.sin(a / 2), 0, 0, Math.cos(a / 2)] } } };
    ws.send(JSON.stringify({ seq: ++seq, normals: true, pose }));
  }, 33);
};
