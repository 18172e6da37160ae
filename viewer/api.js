// The REST and WebSocket addresses of the server that served this page,
// with the bearer token when the server wants one. Errors are the API's
// RFC 9457 problem documents, surfaced as ApiError with their `detail`.

const TOKEN_KEY = 'skinwire.token';

/** A non-2xx answer: `status`, and the problem document's `title`/`detail`. */
export class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }
}

export class Api {
  constructor(storage = globalThis.sessionStorage) {
    this.storage = storage;
    this.token = storage?.getItem(TOKEN_KEY) || '';
  }

  /** Remembers the token for this tab (sessionStorage), or forgets it with ''. */
  setToken(token) {
    this.token = token.trim();
    if (this.token) this.storage?.setItem(TOKEN_KEY, this.token);
    else this.storage?.removeItem(TOKEN_KEY);
  }

  headers(extra = {}) {
    return this.token ? { ...extra, Authorization: `Bearer ${this.token}` } : extra;
  }

  async request(method, path, { body, type, accept } = {}) {
    const headers = this.headers({
      ...(type ? { 'Content-Type': type } : {}),
      ...(accept ? { Accept: accept } : {}),
    });
    let r;
    try {
      r = await fetch(path, { method, headers, body });
    } catch (e) {
      throw new ApiError(0, { title: 'Network error', detail: `the server did not answer (${e.message})` });
    }
    if (!r.ok) {
      let problem;
      try {
        problem = await r.json();
      } catch {
        problem = { title: r.statusText, detail: `HTTP ${r.status}` };
      }
      throw new ApiError(r.status, problem);
    }
    return r;
  }

  async json(method, path, body) {
    const opts = body === undefined ? {} : { body: JSON.stringify(body), type: 'application/json' };
    const r = await this.request(method, path, opts);
    return r.status === 204 ? null : r.json();
  }

  async listRigs() {
    return (await this.json('GET', '/v1/rigs')).rigs;
  }

  /** Uploads a File: a .glb as GLB, anything else as glTF JSON. */
  async upload(file) {
    const glb = /\.glb$/i.test(file.name);
    const name = file.name.replace(/\.(glb|gltf)$/i, '').slice(0, 200) || 'rig';
    const r = await this.request('POST', `/v1/rigs?name=${encodeURIComponent(name)}`, {
      body: file,
      type: glb ? 'model/gltf-binary' : 'model/gltf+json',
    });
    return r.json();
  }

  async gltf(id) {
    return (await this.request('GET', `/v1/rigs/${id}/gltf`, { accept: 'model/gltf-binary' })).arrayBuffer();
  }

  bonesBlending(id) {
    return this.json('GET', `/v1/rigs/${id}/bones-blending`);
  }

  setBonesBlending(id, config) {
    return this.json('PUT', `/v1/rigs/${id}/bones-blending`, config);
  }

  subdivide(id, request) {
    return this.json('POST', `/v1/rigs/${id}/subdivide`, request);
  }

  analyze(id, request) {
    return this.json('POST', `/v1/rigs/${id}/analyze`, request);
  }

  /** A ws:// or wss:// address on this page's server. */
  wsUrl(path) {
    return `${location.protocol === 'https:' ? 'wss:' : 'ws:'}//${location.host}${path}`;
  }

  /** Browsers cannot set Authorization on a WebSocket: the token goes as a subprotocol. */
  wsProtocols() {
    return this.token ? ['skinwire.v1', `bearer.${this.token}`] : ['skinwire.v1'];
  }
}
