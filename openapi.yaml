openapi: 3.1.0
info:
  title: skinwire
  version: 0.1.0
  summary: Real-time skinned-mesh deformation over HTTP and WebSocket.
  description: |
    skinwire stores rigs (glTF 2.0 / GLB) and deforms them with rigid skinning,
    linear blend skinning (LBS), bones blending (Kavan & Žára 2003) or dual
    quaternion skinning. Poses arrive as joint rotations or keyframes over REST
    and WebSocket; deformed vertices leave as `SKW1` binary frames, JSON or a
    posed GLB.

    ## Errors
    Every error, unknown routes (404) and wrong methods (405) included, is an
    RFC 9457 problem document (`application/problem+json`) with `type`,
    `title`, `status` and `detail`, and `request_id`: the answer's
    `X-Request-Id`, which names the request in the server's log (quote it
    when reporting a 5xx). `type` is `/problems/<slug>`:

    | slug | status | meaning |
    |---|---|---|
    | `bad-request` | 400 | malformed JSON, query or parameters |
    | `digest-mismatch` | 400 | `Content-SHA256` does not match the body |
    | `unauthorized` | 401 | missing or wrong bearer token |
    | `not-found` | 404 | no such route or rig |
    | `method-not-allowed` | 405 | the route exists, the method does not |
    | `not-acceptable` | 406 | no acceptable response type in `Accept` |
    | `request-timeout` | 408 | the request (body included) missed the deadline |
    | `payload-too-large` | 413 | the body is over the route's limit |
    | `unsupported-media-type` | 415 | an upload that is neither GLB nor glTF JSON, or a JSON body without a JSON `Content-Type` (so no page on another site can send it as a "simple" request) |
    | `body-timeout` | 408 | the body stopped arriving for `--body-idle-timeout` (default 10 s) |
    | `origin-not-allowed` | 403 | an `Origin` that is neither the server's own nor in `--cors-origins` (every route but `/healthz` and `/readyz`) |
    | `host-not-allowed` | 421 | a `Host` the server does not answer to: loopback names on a loopback listener, else `--allowed-hosts` (DNS rebinding) |
    | `quota-exceeded` | 429 | the caller's tenant is at a quota; `quota` names it (`rigs`, `stored-bytes`, `channels`, `websockets`) |
    | `cost-exceeded` | 422 | the job's estimated work (a formula of its input: vertices, influences, poses, levels, triangles, methods, joints) is past `--max-job-cost`; refused before it starts |
    | `degenerate-mesh` | 422 | an edge shared by more than 16 triangles: no curvature or adaptive refinement is defined on it |
    | `upgrade-required` | 426 | a WebSocket route called without an upgrade |
    | `invalid-gltf` | 422 | the importer refused the file (`detail` says why) |
    | `external-uri` | 422 | the glTF refers to files outside the upload |
    | `rig-limit` | 422 | the rig exceeds an import limit (named in `detail`) |
    | `invalid-pose` | 422 | unknown joint, bad quaternion, non-finite value |
    | `unknown-clip` | 422 | the rig has no such clip |
    | `invalid-layer` | 422 | a clip layer's weight is outside [0, 1], a time is not finite, or its mask names a joint the rig lacks (`detail` names the layer) |
    | `invalid-morph` | 422 | a pose's `morph` names no mesh (or several), a target the mesh lacks, the wrong number of weights, or a weight beyond f32 range; or the rig has no morph targets |
    | `invalid-bones-blending` | 422 | the configuration does not fit the rig |
    | `not-deformable` | 422 | the method needs rotations the pose does not give |
    | `method-unavailable` | 422 | `cor` on a rig whose centers of rotation were not computed (over `--max-center-terms`) |
    | `invalid-query` | 422 | a surface query's rays or points are not finite, a direction is zero, a `max_distance` is negative, there are too many, `max_hits` is out of range, or the answer could pass 16 MiB (hits × the rig's longest joint name); on a stream, a raycast past one frame's work |
    | `no-frame` | 409 | a stream's `raycast` before the stream has made a frame (a stream error message, not an HTTP status) |
    | `batch-too-large` | 422 | too many poses, or too many bytes, in a batch |
    | `overloaded` | 503 | compute queue full; retry after `Retry-After` seconds |
    | `not-ready` | 503 | the store is still loading, or cannot be listed |
    | `too-many-connections` | 503 | the connection cap is reached (sent raw, then the connection is closed) |
    | `too-many-websockets` | 503 | the WebSocket session cap is reached (before the upgrade) |
    | `store-read-only` | 503 | the data folder cannot be written; nothing was stored |
    | `store-unavailable` | 503 | the shared store (NATS, `--store nats://`) cannot be reached; the write was not acknowledged (retry it: an upload cut off by the connection's loss may still appear as a rig of its own, never as half of one) |
    | `insufficient-storage` | 507 | the data folder is full; nothing was stored |
    | `rig-unreadable` | 500 | the rig's stored source no longer decodes (rigs are registered from their metadata at start and decoded at first use); logged on the server; the rig stays stored and listed until deleted |
    | `internal` | 500 | logged on the server; never detailed to clients |

    ## The `SKW1` frame
    Used by REST (`application/octet-stream`) and WebSocket (binary
    messages). All little-endian:

    | bytes | field |
    |---|---|
    | 0–3 | magic `SKW1` |
    | 4–7 | u32 sequence number (0 outside streams; the index in a batch) |
    | 8–11 | u32 vertex count N |
    | 12–15 | u32 flags: bit 0 positions present, bit 1 normals present, bit 2 quantised (`q16`), bit 3 compressed (`mq16`), bit 4 bounds trailer |
    | 16… | N×3 f32 positions, then N×3 f32 normals when bit 1 is set |
    | then, with bit 4 | f32×3 minimum and f32×3 maximum of the positions (asked for with `?bounds=true`) |

    Vertices are in the rig's vertex order: mesh nodes in ascending node
    index, then primitives in order, then vertices in accessor order.

    **The `q16` layout** (flag bit 2; a stream opts in with
    `?encoding=q16`): half the bytes, for viewers on real networks. After
    the same 16-byte header:

    | bytes | field |
    |---|---|
    | 16–27 | f32×3 `origin`: the low corner of a box around every position |
    | 28–39 | f32×3 `step`: the box's size / 65535 per axis |
    | 40… | N×3 u16 positions, `p = origin + q × step`; then N×3 i16 normals, `n = q / 32767`, when bit 1 is set |

    The box holds every position and is at most twice the frame's
    bounding box per axis (the bounding box itself, or on a stream a box
    carried over from the last frame or taken from the joints' moved rest
    boxes). A position is within half a step of the f32 value: 30 µm on a
    2 m character at worst.
    A pose that deforms vertices beyond the f32 range gets an
    `invalid-pose` error message instead of a frame.

    **The `mq16` layout** (flags bits 2 and 3; a viewer opts in with
    `GET …/watch?encoding=mq16`): the `q16` frame's integers through
    meshoptimizer's vertex codec (version 1, 8-byte vertices `[x, y, z,
    0]` as u16), as a key frame or as residuals against the frames this
    viewer was sent last. After the `SKW1` header and the `q16` box
    (bytes 0–39, as above):

    | bytes | field |
    |---|---|
    | 40 | u8 prediction: 0 key, 1 the previous frame, 2 linear (`2·previous − the one before`, wrapping u16) |
    | 41 | u8 bits: 16 |
    | 42–43 | reserved, 0 |
    | 44–47 | u32 reference: the sequence number of the newest frame the prediction reads (`seq − 1`, or after frames the viewer skipped the last one it received; linear also reads `reference − 1`), or `seq` for a key frame |
    | 48–51 | u32 P: bytes of the position stream |
    | 52–55 | u32 M: bytes of the normal stream (0 without normals) |
    | 56–59 | u32 CRC-32 (IEEE) of the decoded `q16` frame |
    | 60… | P bytes, then M bytes: the codec streams |

    A predicted value is `residual + prediction` (wrapping u16), the
    history positions first re-expressed over this frame's box if it
    moved: per axis `clamp(floor(q·k + b + 0.5), 0, 65535)` with `k =
    step_old / step` and `b = (origin_old − origin) / step`, computed in
    f64 from the f32 box values. Decoding gives the `q16` frame byte for
    byte (with bit 3 cleared), checked by the CRC. The server sends each
    viewer a form its last frames allow: linear when it has the two frames
    before, else predicted from the last frame it received (a viewer on a
    slow link skips frames and still gets predicted frames), else a key
    frame (on joining), so every frame it receives decodes at once. A
    decoder refuses a predicted frame whose reference is not the frame it
    decoded last (`missing-reference`), and sizes nothing before checking
    the vertex count against its limit and against what the stream can
    hold (at most 128 vertices per byte of P: a block of 256 vertices
    costs at least its 2 control bytes). Decoders are in
    `clients/js/mq16.js` and `clients/python/mq16.py`; the Rust one is
    `skinwire::wire::mq16`.
  license:
    name: MIT OR Apache-2.0
servers:
  - url: http://127.0.0.1:8080
security:
  - {}
  - bearer: []
tags:
  - name: rigs
  - name: deform
  - name: subdivision
    description: The paper's triangle subdivision near joints and its skin-quality metrics.
  - name: surface
    description: >-
      Raycasts, nearest points and per-joint boxes on the deformed surface,
      for every method.
  - name: streams
  - name: operations
  - name: viewer
    description: The web viewer served with the API.
paths:
  /v1/rigs:
    post:
      tags: [rigs]
      operationId: createRig
      summary: Upload a rig
      description: |
        The body is a GLB, or glTF JSON whose buffers and images are all
        `data:` URIs. Limited to `--max-upload` bytes (default 256 MiB); a
        `Content-Length` past it is 413 before the body is read. All upload
        bodies being read at once share `--max-upload-in-flight` bytes
        (default 1 GiB; an upload without `Content-Length` holds the upload
        limit): past it, 503 with `Retry-After`.
      parameters:
        - name: name
          in: query
          required: false
          description: A display name, 1–200 characters. Defaults to the id.
          schema: { type: string, minLength: 1, maxLength: 200 }
        - name: Content-SHA256
          in: header
          required: false
          description: Hex SHA-256 of the body; a mismatch is 400.
          schema: { type: string, pattern: "^[0-9a-fA-F]{64}$" }
      requestBody:
        required: true
        content:
          model/gltf-binary:
            schema: { type: string, contentEncoding: binary }
          model/gltf+json:
            schema: { type: object }
      responses:
        "201":
          description: Stored.
          headers:
            Location:
              description: "`/v1/rigs/{id}`"
              schema: { type: string }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/RigSummary" }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
    get:
      tags: [rigs]
      operationId: listRigs
      summary: List the caller's rigs, oldest first, a page at a time
      description: |
        A page holds at most `limit` rigs and about 1 MiB; when more follow,
        `next_cursor` is present: pass it as `cursor` for the next page.
        A tenant sees its own rigs only.
      parameters:
        - name: limit
          in: query
          required: false
          schema: { type: integer, minimum: 1, maximum: 1000, default: 100 }
        - name: cursor
          in: query
          required: false
          description: A `next_cursor` this server gave; any other value is 400.
          schema: { type: string }
      responses:
        "200":
          description: A page of the caller's rigs.
          content:
            application/json:
              schema:
                type: object
                required: [rigs]
                properties:
                  rigs:
                    type: array
                    items: { $ref: "#/components/schemas/RigSummary" }
                  next_cursor:
                    type: string
                    description: Present when more rigs follow this page.
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}:
    parameters:
      - $ref: "#/components/parameters/RigId"
    get:
      tags: [rigs]
      operationId: getRig
      summary: A rig's summary
      responses:
        "200":
          description: The summary.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/RigSummary" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
    delete:
      tags: [rigs]
      operationId: deleteRig
      summary: Delete a rig, its stored files and its channels
      responses:
        "204": { description: Deleted. }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/gltf:
    parameters:
      - $ref: "#/components/parameters/RigId"
    get:
      tags: [rigs]
      operationId: getRigGltf
      summary: The stored rig as a skinned GLB
      description: |
        The canonical GLB skinwire wrote at upload: joints with their rest
        transforms, weights, inverse bind matrices, clips, materials and
        textures, and morph targets (each morphable mesh instance as a mesh
        and node of its own, with sparse accessors, default weights,
        `targetNames` and its clips' `weights` channels). Byte-identical
        across restarts.
      responses:
        "200":
          description: The GLB.
          content:
            model/gltf-binary:
              schema: { type: string, contentEncoding: binary }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/bones-blending:
    parameters:
      - $ref: "#/components/parameters/RigId"
    get:
      tags: [rigs]
      operationId: getBonesBlending
      summary: The bones-blending configuration as last set
      responses:
        "200":
          description: The configuration (the shape PUT takes).
          content:
            application/json:
              schema: { $ref: "#/components/schemas/BonesBlendingConfig" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
    put:
      tags: [rigs]
      operationId: putBonesBlending
      summary: Replace the bones-blending configuration
      description: 'Persisted with the rig. The default is `{"binding": "weights"}`.' 
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/BonesBlendingConfig" }
      responses:
        "200":
          description: The updated summary.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/RigSummary" }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/deform:
    parameters:
      - $ref: "#/components/parameters/RigId"
    post:
      tags: [deform]
      operationId: deform
      summary: Deform the rig at one pose
      description: |
        The response type follows `Accept`: `application/octet-stream` (the
        default, also for `*/*`) gives an `SKW1` frame, `application/json`
        gives `{"positions": [...], "normals": [...]}`, `model/gltf-binary`
        gives the posed mesh as a static GLB.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/DeformRequest" }
      responses:
        "200":
          description: The deformed vertices.
          content:
            application/octet-stream:
              schema: { $ref: "#/components/schemas/Skw1Frame" }
            application/json:
              schema: { $ref: "#/components/schemas/JsonFrame" }
            model/gltf-binary:
              schema: { type: string, contentEncoding: binary }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "406": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/deform/batch:
    parameters:
      - $ref: "#/components/parameters/RigId"
    post:
      tags: [deform]
      operationId: deformBatch
      summary: Deform the rig at many poses
      description: |
        The response is the `SKW1` frames one after another, `seq` = the
        pose's index. At most 1,024 poses and `--max-batch-bytes` of frames
        (default 16 MiB); a larger batch is 422 `batch-too-large` before any
        frame is computed.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/BatchRequest" }
      responses:
        "200":
          description: Concatenated frames.
          content:
            application/octet-stream:
              schema: { type: string, contentEncoding: binary }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "406": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/subdivide:
    parameters:
      - $ref: "#/components/parameters/RigId"
    post:
      tags: [subdivision]
      operationId: subdivide
      summary: A new rig, refined near joints (paper §3, 1:3 or 1:4)
      description: |
        Refines the triangles *connected to* the named joints (all three
        vertices bound to one of them: by the rig's bones-blending binding
        when it has a configuration other than the default, else by each
        vertex's dominant joint) and stores the result as a **new rig**;
        the original is kept. `1:4` puts a vertex at each edge midpoint and
        divides neighbours that share a split edge into 2, 3 or 4 (T-vertex
        repair), so the mesh stays conforming; `1:3` puts one at the
        centroid. New vertices interpolate position, normal, UVs and LBS
        weights (the heaviest kept, renormalised); bones blending's `t` is
        recomputed on the new mesh. Seams (equal positions) stay welded.

        `levels` (1–4) refines that many times. `adaptive` refines, level
        after level, the triangles of each joint whose curvature at the
        test pose exceeds its rest curvature by more than
        `max_curvature_deg`, until none does, 8 levels are done, or the next
        level would pass `max_triangles`; `derived_from.stop` says which.
        A fixed level that would pass `max_triangles` (default and maximum:
        the server's `--max-subdivide-triangles`, 2,000,000) is 422
        `budget-exceeded`.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/SubdivideRequest" }
            examples:
              levels: { value: { joints: [elbow], scheme: "1:4", levels: 1 } }
              adaptive:
                value:
                  joints: [elbow]
                  adaptive: { max_curvature_deg: 10, pose: { joints: { elbow: { delta_rotation: [0, 0, 0.7071, 0.7071] } } }, max_triangles: 200000 }
      responses:
        "201":
          description: The new rig's summary, with `derived_from`.
          headers:
            Location:
              description: The new rig, `/v1/rigs/{id}`.
              schema: { type: string }
          content:
            application/json:
              schema: { $ref: "#/components/schemas/RigSummary" }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/analyze:
    parameters:
      - $ref: "#/components/parameters/RigId"
    post:
      tags: [subdivision]
      operationId: analyze
      summary: Skin-quality metrics per method and joint at one pose
      description: |
        Deforms the rig with each method and measures, per joint, over the
        triangles connected to it and the vertices bound to it (the same
        rule as `subdivide`, the same for every method): the paper's
        curvature (max, mean, 95th percentile of the largest angle between
        a triangle's normal and its edge neighbours', degrees), posed and at
        rest; the relative change of the vertices' distance to the joint
        (paper §5); their distance to the bone axis, posed over rest (0: an
        LBS candy-wrapper collapse, 1: kept); and, for a closed mesh, the
        signed volume posed over rest.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/AnalyzeRequest" }
      responses:
        "200":
          description: The metrics.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/Analysis" }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/raycast:
    parameters:
      - $ref: "#/components/parameters/RigId"
    post:
      tags: [surface]
      operationId: raycast
      summary: Where rays meet the posed surface
      description: |
        Poses the rig as `deform` does (a pose, a clip at a time, or clip layers,
        with morph weights) and casts each ray against the deformed triangles of
        every primitive, in the frame's space (glTF world space for a skinned
        mesh). A ray meets both faces of a triangle; distances are along the
        normalised direction. `hits: closest` (the default) reports each ray's
        nearest hit, `all` every hit nearest first, at most `max_hits` (default
        16; rays × `max_hits` at most 16,384). The answers equal testing every
        triangle: the tree (built once per rig at rest, refitted per frame)
        only skips boxes that cannot hold a hit. A ray within about 10⁻⁸
        radians of a triangle's plane does not hit it. A zero or non-finite
        direction, a non-finite origin, a negative `max_distance`, more than
        1,024 rays, a `max_hits` out of range, or an answer that could pass
        16 MiB (its hits × the rig's longest joint name) is 422 `invalid-query`;
        `max_hits` without `hits: all` is 400. The job's cost (every ray may
        meet every triangle) is checked against `--max-job-cost` first; a
        costly one runs as a long job, stopped at the deadline (408). A pose
        that takes the frame past f32's range is 422 `invalid-pose`.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/RaycastRequest" }
      responses:
        "200":
          description: Each ray's hits, in the order of `rays`.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/RaycastAnswer" }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "406": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/nearest:
    parameters:
      - $ref: "#/components/parameters/RigId"
    post:
      tags: [surface]
      operationId: nearest
      summary: The nearest points of the posed surface
      description: |
        Poses the rig as `deform` does and finds, for each query point, the
        nearest point of the deformed surface, with the same fields as a ray
        hit (`distance` from the query point). `null` where nothing is within
        `max_distance`. At most 1,024 points; a non-finite point or a negative
        `max_distance` is 422 `invalid-query`.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/NearestRequest" }
      responses:
        "200":
          description: Each point's nearest surface point, in the order of `points`.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/NearestAnswer" }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "406": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/bounds:
    parameters:
      - $ref: "#/components/parameters/RigId"
    post:
      tags: [surface]
      operationId: bounds
      summary: The posed frame's box and each joint's
      description: |
        Poses the rig as `deform` does and answers the frame's box and, for
        each joint that dominates any vertex (its largest weight), the box of
        the vertices it dominates (`joint_rule: dominant`): the boxes
        partition the mesh, and their union is the frame's box.
      requestBody:
        required: true
        content:
          application/json:
            schema: { $ref: "#/components/schemas/BoundsRequest" }
      responses:
        "200":
          description: The boxes.
          content:
            application/json:
              schema: { $ref: "#/components/schemas/BoundsAnswer" }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "406": { $ref: "#/components/responses/Problem" }
        "408": { $ref: "#/components/responses/Problem" }
        "413": { $ref: "#/components/responses/Problem" }
        "415": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "422": { $ref: "#/components/responses/Problem" }
        "503": { $ref: "#/components/responses/Problem" }
  /v1/rigs/{id}/stream:
    parameters:
      - $ref: "#/components/parameters/RigId"
      - name: channel
        in: query
        required: false
        description: Also publish every frame to this channel (1–64 of `[A-Za-z0-9._-]`).
        schema: { type: string, pattern: "^[A-Za-z0-9._-]{1,64}$" }
      - name: encoding
        in: query
        required: false
        description: |
          The layout of this stream's frames (and of its channel's):
          `f32` (the default, the core's floats bit for bit) or `q16`
          (16-bit, half the bytes; see the `SKW1` frame above); or `mq16`:
          this socket gets the `q16` frames compressed (see the `mq16`
          layout above; the stream's socket receives every frame, so
          after the first each is predicted), its channel the `q16`
          frames. Another value is 400.
        schema: { type: string, enum: [f32, q16, mq16], default: f32 }
      - name: bounds
        in: query
        required: false
        description: |
          `true`: every f32 frame ends with its positions' bounding box
          (flag bit 4, 24 bytes), so a viewer culls and picks without a
          pass over the vertices; absent or `false`: today's layout,
          exactly `16 + 12·N` bytes per array. A `q16` or `mq16` frame's
          box already bounds it, so `true` with those is 400, as is any
          other value.
        schema: { type: string, enum: ["true", "false"], default: "false" }
      - name: echo
        in: query
        required: false
        description: |
          `false` (with `channel` only, else 400): the poster's socket gets
          no binary frames, only text messages (errors, `timestamps`,
          `joint_bounds`, raycast answers); its
          frames go to the channel alone, so a remote poster driving
          viewers does not download every frame it publishes. Absent or
          `true`: the poster gets its frames too. Another value is 400.
        schema: { type: string, enum: ["true", "false"], default: "true" }
      - name: joint_bounds
        in: query
        required: false
        description: |
          `true`: every frame is preceded by the text message
          `{"type": "joint_bounds", "seq", "bounds", "joint_rule":
          "dominant", "joints": [{"index", "name", "min", "max"}]}`, the
          `BoundsAnswer` of the frame as sent: the boxes of the positions
          the client decodes (dequantised for `q16` and `mq16`, so within
          one quantisation step of `POST …/bounds` at the same pose). Each
          joint's box is that of the vertices it dominates; joints that
          dominate none are left out. Another value is 400.
        schema: { type: string, enum: ["true", "false"], default: "false" }
    get:
      tags: [streams]
      operationId: stream
      summary: A pose stream (WebSocket)
      description: |
        Upgrades to a WebSocket. The server first sends the text
        `{"type": "hello", "rig": RigSummary}`. The client sends JSON text
        messages (`StreamMessage`); the server answers with binary `SKW1`
        frames.

        - **Direct:** `{"seq": n, "method"?, "normals"?, "pose": Pose}`,
          `{"seq": n, "clip": ClipRef}` or `{"seq": n, "layers": Layers,
          "pose"?: Pose}` gives one frame with `seq` echoed.
        - **Keyframes:** `{"keyframe": {"time": s, "pose": Pose}}` buffers
          timestamped poses; `{"configure": {"fps": 60, "delay_ms": 100,
          "method"?, "normals"?, "timestamps"?}}` starts output at `fps`. The
          playback time is wall time since the first keyframe, minus
          `delay_ms` (a jitter buffer); frames interpolate the keyframes
          around it (slerp), hold the first before it and the last after.
          Out-of-order keyframes are sorted in; late ones still serve later
          frames; at most 256 are buffered. With `timestamps`, each frame is
          preceded by `{"type": "frame", "seq", "time"}`.
        - **Playback:** `{"play": {"clip" | "layers", "fade_ms"?: 0,
          "speed"?: 1.0, "loop"?: true, "fps"?: 60, "method"?, "normals"?}}`
          plays a stored clip, or layers each advancing from its own time;
          with `fade_ms` it crossfades from what is playing (slerp of the two
          poses by the fraction of the fade gone). `{"stop": {}}` stops
          playback and keyframe output.
        - **Raycast:** `{"raycast": {"id"?, "rays": [Ray], "hits"?,
          "max_hits"?}}` casts the rays (as `POST …/raycast`, with its
          limits) at the stream's latest frame: its pose as deformed and
          its method, in `f32`, whatever the stream's encoding. The answer
          is the text `{"type": "raycast", "id", "seq", "method", "rays"}`,
          `seq` the frame the rays met and `rays` as in `RaycastAnswer`.
          Before any frame it is an error with status 409
          (`/problems/no-frame`); bad rays are 422 (`invalid-query`), and
          so is a raycast past one frame's work (2²² units: a stream's job
          has no request deadline; cast more through `POST …/raycast`).
          Errors of a raycast carry its `id`. It is
          priced as the REST query, and refused past the job budget.

        A bad message gets the text `{"type": "error", "problem": Problem}`
        and the stream stays open. Close codes: 1001 server shutdown, 1003 a
        binary client message, 1009 a message over 1 MiB (`--ws-max-message`),
        4008 neither a message from the client nor output (keyframes, a
        clip playing) for `--ws-idle-timeout` (default 120 s).
      responses:
        "101": { description: Switching to the WebSocket protocol. }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "426": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "503":
          description: The rig or the server has its most channels open (`--max-channels-per-rig`, `--max-channels`); a channel is opened by a poster (viewers only wait for one) and freed when its last poster and viewer leave. A tenant's channels and WebSockets also have quotas (429).
          headers:
            Retry-After: { schema: { type: integer } }
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
  /v1/rigs/{id}/watch:
    parameters:
      - $ref: "#/components/parameters/RigId"
      - name: channel
        in: query
        required: true
        schema: { type: string, pattern: "^[A-Za-z0-9._-]{1,64}$" }
      - name: encoding
        in: query
        required: false
        description: |
          Absent: frames come in the poster's encoding (each frame's
          flags say which). `mq16`: compressed from it (see the `mq16`
          layout above); `f32` and `q16` posters' channels alike. Any
          other value is 400.
        schema: { type: string, enum: [mq16] }
    get:
      tags: [streams]
      operationId: watch
      summary: Watch a channel (WebSocket)
      description: |
        Upgrades to a WebSocket. The server sends
        `{"type": "hello", "rig": RigSummary, "channel": NAME}`, then the
        channel's current frame at once (if any), then every newer frame the
        viewer keeps up with. Latest-value-wins: a slow viewer skips frames
        and slows neither the poster nor other viewers; one that accepts
        nothing for 30 s is closed. Frames come in the poster's encoding
        (each frame's flags say which), or with `?encoding=mq16`
        compressed, each decodable on its own or against frames this viewer
        received.
      responses:
        "101": { description: Switching to the WebSocket protocol. }
        "400": { $ref: "#/components/responses/Problem" }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
        "426": { $ref: "#/components/responses/Problem" }
        "429": { $ref: "#/components/responses/Problem" }
        "503":
          description: The rig or the server has its most channels open (`--max-channels-per-rig`, `--max-channels`); a channel is opened by a poster (viewers only wait for one) and freed when its last poster and viewer leave. A tenant's channels and WebSockets also have quotas (429).
          headers:
            Retry-After: { schema: { type: integer } }
          content:
            application/problem+json:
              schema: { $ref: "#/components/schemas/Problem" }
  /:
    get:
      tags: [viewer]
      operationId: root
      summary: Leads to the web viewer
      security: [{}]
      responses:
        "308":
          description: Permanent redirect to `/viewer`.
          headers:
            Location: { schema: { type: string, const: /viewer } }
        "403": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
  /viewer:
    get:
      tags: [viewer]
      operationId: viewer
      summary: The web viewer
      description: |
        A page that renders the server's frames with three.js (no skinning
        in the browser): a rig picker and drag-and-drop upload, posing by
        swing and twist sliders, clip playback, the encodings, a split view
        of two methods, the bones-blending configuration, subdivision and
        analysis. `?rig=ID&channel=NAME` watches a channel. Served from the
        binary, with `Content-Security-Policy` allowing this origin only
        (and `'wasm-unsafe-eval'` for the mq16 codec); no token is needed
        for the page, which asks for one when the API answers 401.
      security: [{}]
      parameters:
        - name: rig
          in: query
          required: false
          schema: { type: string }
        - name: channel
          in: query
          required: false
          schema: { type: string, pattern: "^[A-Za-z0-9._-]{1,64}$" }
      responses:
        "200":
          description: The page.
          headers:
            ETag: { schema: { type: string } }
            Content-Security-Policy: { schema: { type: string } }
          content:
            text/html:
              schema: { type: string }
        "304": { description: Not modified (`If-None-Match`). }
        "403": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
  /viewer/{file}:
    get:
      tags: [viewer]
      operationId: viewerFile
      summary: One of the viewer's files
      description: |
        Its scripts (`app.js`, …), style sheet and the vendored three.js
        (`vendor/three/…`, refreshed by `viewer/vendor/refresh.sh`). Our
        files are revalidated on every load (`no-cache` with an ETag), the
        vendored ones cached for a day. Gzipped (`Content-Encoding: gzip`,
        its own ETag) when `Accept-Encoding` allows it: three.js is about
        a fifth of its 2.1 MB then.
      security: [{}]
      parameters:
        - name: file
          in: path
          required: true
          description: A path under `/viewer/`, which may contain `/`.
          schema: { type: string }
      responses:
        "200":
          description: The file.
          headers:
            ETag: { schema: { type: string } }
          content:
            text/javascript:
              schema: { type: string }
            text/css:
              schema: { type: string }
            text/plain:
              schema: { type: string }
        "304": { description: Not modified (`If-None-Match`). }
        "403": { $ref: "#/components/responses/Problem" }
        "404": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
  /openapi.yaml:
    get:
      tags: [operations]
      operationId: openapi
      summary: This document
      security: [{}]
      responses:
        "200":
          description: OpenAPI 3.1 YAML (this document).
          content:
            application/yaml:
              schema: { type: object, description: "This OpenAPI document." }
        "403": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
  /healthz:
    get:
      tags: [operations]
      operationId: healthz
      summary: The process is up
      security: [{}]
      responses:
        "200":
          description: Up.
          content:
            application/json:
              schema:
                type: object
                properties:
                  status: { const: ok }
  /readyz:
    get:
      tags: [operations]
      operationId: readyz
      summary: The store is loaded
      security: [{}]
      responses:
        "200":
          description: Ready.
          content:
            application/json:
              schema:
                type: object
                properties:
                  status: { const: ready }
                  rigs: { type: integer, description: "Rigs stored; left out where tokens name tenants (it would tell each how much the others store)." }
        "503": { $ref: "#/components/responses/Problem" }
  /metrics:
    get:
      tags: [operations]
      operationId: metrics
      summary: Prometheus metrics
      description: |
        Text exposition format. `skinwire_http_requests_total{route,method,status}`,
        `skinwire_http_request_duration_seconds{route}`, `skinwire_frames_total{source}`,
        `skinwire_frame_bytes_total{source}`, `skinwire_q16_frames_total{path}`
        (`kernel`: quantised straight from the LBS kernel; `floats`: deformed,
        then quantised), `skinwire_streams_open`,
        `skinwire_viewers`, `skinwire_viewer_frames_skipped_total`,
        `skinwire_mq16_frames_total{form}` (`key`, `previous`, `linear`),
        `skinwire_viewer_frames_per_second{encoding}` and
        `skinwire_viewer_bytes_per_second{encoding}` (histograms: one sample
        per viewer per second in which its channel had frames, so a viewer
        on a slow link shows as the frames it got, latest-value-wins),
        `skinwire_pool_checkouts_total`, `skinwire_pool_hits_total`,
        `skinwire_pool_misses_total`, `skinwire_pool_waits_total`,
        `skinwire_overload_rejections_total`, `skinwire_rigs_stored`,
        `skinwire_rigs_loaded`, `skinwire_rig_memory_bytes`,
        `skinwire_rig_resident_bytes{rig}`, `skinwire_rig_array_bytes{rig}`,
        `skinwire_pool_workspace_bytes{rig}`, `skinwire_connections_open`,
        `skinwire_connections_refused_total`, `skinwire_websockets_refused_total`.
        Every label set is bounded: `method` is a standard method or `other`,
        `route` a route template or `unmatched`, `rig` a stored rig (its
        series go when it is deleted or evicted). Because `rig` names rig ids,
        `/metrics` needs the bearer token whenever `/v1` does.
      security: [{}, { bearer: [] }]
      responses:
        "200":
          description: Metrics.
          content:
            text/plain:
              schema: { type: string }
        "401": { $ref: "#/components/responses/Problem" }
        "403": { $ref: "#/components/responses/Problem" }
        "421": { $ref: "#/components/responses/Problem" }
components:
  securitySchemes:
    bearer:
      type: http
      scheme: bearer
      description: Required on /v1 routes when the server runs with `--token`.
  parameters:
    RigId:
      name: id
      in: path
      required: true
      description: The opaque id the server gave at upload (32 hex digits).
      schema: { type: string, pattern: "^[0-9a-f]{32}$" }
  responses:
    Problem:
      description: An RFC 9457 problem.
      headers:
        Retry-After:
          description: Seconds to wait (503 only).
          schema: { type: integer }
      content:
        application/problem+json:
          schema: { $ref: "#/components/schemas/Problem" }
  schemas:
    Problem:
      type: object
      required: [type, title, status, detail]
      properties:
        type: { type: string, format: uri-reference, examples: ["/problems/not-found"] }
        title: { type: string }
        status: { type: integer }
        detail: { type: string }
        retry_after: { type: integer, description: Same as the Retry-After header. }
        request_id: { type: string, description: "The answer's X-Request-Id: the client's, or one the server made." }
        quota: { type: string, enum: [rigs, stored-bytes, channels, websockets], description: "429 `quota-exceeded` only: the tenant's quota that is reached." }
    Joint:
      type: object
      required: [index, name, node, parent]
      properties:
        index: { type: integer, description: Skeleton index; poses may name joints by it. }
        name: { type: string, description: "The node's name, or `node_<i>`." }
        node: { type: integer, description: The glTF node. }
        parent: { type: [integer, "null"] }
    Clip:
      type: object
      required: [index, name, duration, start]
      properties:
        index: { type: integer }
        name: { type: string, description: "From the file, or `animation_<i>`." }
        duration: { type: number, description: Seconds from first to last key. }
        start: { type: number, description: Time of the first key. }
    RigSummary:
      type: object
      required: [id, name, vertex_count, triangle_count, joints, clips, morph, bones_blending, warnings, content_sha256, created_at]
      properties:
        id: { type: string }
        name: { type: string }
        vertex_count: { type: integer }
        triangle_count: { type: integer }
        max_influences: { type: integer }
        joints: { type: array, items: { $ref: "#/components/schemas/Joint" } }
        clips: { type: array, items: { $ref: "#/components/schemas/Clip" } }
        morph:
          type: array
          description: The meshes with morph targets, one entry per node that instances one (empty for a rig without).
          items: { $ref: "#/components/schemas/MorphMesh" }
        bones_blending: { $ref: "#/components/schemas/BonesBlendingState" }
        warnings: { type: array, items: { type: string } }
        content_sha256: { type: string, description: SHA-256 of the uploaded bytes. }
        created_at: { type: string, format: date-time }
        derived_from: { $ref: "#/components/schemas/Derivation" }
    MorphMesh:
      type: object
      required: [mesh, node, keys, targets, target_count, weights]
      properties:
        mesh: { type: integer, description: The glTF mesh index. }
        node: { type: integer, description: The glTF node that instances it. }
        keys:
          type: array
          items: { type: string }
          description: "What a pose's `morph` may name it by: the mesh's name, the node's name, the mesh index in decimal."
        targets:
          type: array
          items: { type: string }
          description: "Target names from `mesh.extras.targetNames`; empty if the file has none (then name targets by decimal index)."
        target_count: { type: integer }
        weights: { type: array, items: { type: number }, description: "Default weights: the node's, else the mesh's, else zero." }
    BonesBlendingState:
      type: object
      description: The configuration as resolved, with the values used and the vertices bound.
      required: [binding, joints, bound_vertices]
      properties:
        binding: { enum: [geometric, weights] }
        bound_vertices: { type: integer }
        joints:
          type: array
          items:
            type: object
            properties:
              joint: { type: string }
              index: { type: integer }
              parent: { type: [integer, "null"] }
              child: { type: [string, "null"] }
              t_min: { type: [number, "null"] }
              t_max: { type: [number, "null"] }
              t_curve: { enum: [linear, smoothstep] }
              vertices: { type: integer }
    JointRef:
      description: A joint name, or its index (as a number or a decimal string).
      oneOf:
        - { type: string }
        - { type: integer, minimum: 0 }
    BonesBlendingConfig:
      type: object
      additionalProperties: false
      properties:
        binding:
          enum: [geometric, weights]
          default: weights
          description: |
            `geometric`: distance along the bone from the joint towards its
            child (paper §3). `weights`: a vertex whose two largest weights
            are on a parent and its child gets `t = w_child/(w_parent + w_child)`.
        joints:
          type: array
          description: The enabled joints; may be omitted with `weights` (every parent–child pair found is used).
          items:
            type: object
            required: [joint]
            additionalProperties: false
            properties:
              joint: { $ref: "#/components/schemas/JointRef" }
              t_min: { type: number, description: "Geometric: t' where only the parent's motion applies. Default from the weight region, else −L/4." }
              t_max: { type: number, description: "Geometric: t' where all of the joint's motion applies. Default from the weight region, else +L/4." }
              child: { $ref: "#/components/schemas/JointRef" }
              t_curve: { enum: [linear, smoothstep], default: linear }
    JointPose:
      type: object
      additionalProperties: false
      properties:
        rotation: { $ref: "#/components/schemas/Quat", description: Replaces the rest rotation. }
        delta_rotation: { $ref: "#/components/schemas/Quat", description: "The paper's T(j), after the rest rotation." }
        translation: { $ref: "#/components/schemas/Vec3" }
        scale: { $ref: "#/components/schemas/Vec3" }
    Quat:
      type: array
      description: "[x, y, z, w]; normalised; non-finite or norm below 1e-6 is 422."
      items: { type: number }
      minItems: 4
      maxItems: 4
    Vec3:
      type: array
      items: { type: number }
      minItems: 3
      maxItems: 3
    Pose:
      type: object
      additionalProperties: false
      properties:
        joints:
          type: object
          description: Overrides keyed by joint name or decimal index; other joints keep their rest transform.
          additionalProperties: { $ref: "#/components/schemas/JointPose" }
        morph:
          type: object
          description: |
            Morph-target weights keyed by mesh: the mesh's name, the name of a
            node that instances it, or its index in decimal (a key that names
            more than one mesh is 422). A list gives one weight per target; an
            object sets targets by name (or decimal index) and leaves the rest
            at their defaults. Meshes not named keep their default weights.
            Morphing is in bind space, before skinning, for every method.
          additionalProperties:
            oneOf:
              - { type: array, items: { type: number } }
              - { type: object, additionalProperties: { type: number } }
    ClipRef:
      type: object
      additionalProperties: false
      required: [time]
      description: Exactly one of name or index.
      properties:
        name: { type: string }
        index: { type: integer }
        time: { type: number, description: Seconds; clamped to the keys unless loop. }
        loop: { type: boolean, default: false }
    Method:
      enum: [lbs, bones_blending, dqs, rigid, cor]
      default: lbs
      description: >-
        `bones_blending` uses the rig's configuration. `cor` is skinning with
        optimized centers of rotation (Le & Hodgins 2016), computed when the
        rig is stored; on a rig whose centers were over the server's budget
        (its `warnings` say so) it is 422 `method-unavailable`.
    DeformRequest:
      type: object
      additionalProperties: false
      description: >-
        Exactly one of pose, clip or layers (`null` counts as absent); a pose
        may go with layers, and then its joints' components and morph
        weights are written over the blend.
      properties:
        method: { $ref: "#/components/schemas/Method" }
        pose: { anyOf: [{ $ref: "#/components/schemas/Pose" }, { type: "null" }] }
        clip: { anyOf: [{ $ref: "#/components/schemas/ClipRef" }, { type: "null" }] }
        layers: { anyOf: [{ $ref: "#/components/schemas/Layers" }, { type: "null" }] }
        normals: { type: boolean, default: false }
    Ray:
      type: object
      additionalProperties: false
      required: [origin, direction]
      properties:
        origin: { $ref: "#/components/schemas/Vec3" }
        direction:
          allOf: [{ $ref: "#/components/schemas/Vec3" }]
          description: Any non-zero length; normalised by the server.
        max_distance:
          description: The farthest hit that counts (absent or null, any).
          anyOf: [{ type: number, minimum: 0 }, { type: "null" }]
    RaycastRequest:
      type: object
      additionalProperties: false
      required: [rays]
      description: Exactly one of pose, clip or layers, as for `deform`.
      properties:
        method: { $ref: "#/components/schemas/Method" }
        pose: { anyOf: [{ $ref: "#/components/schemas/Pose" }, { type: "null" }] }
        clip: { anyOf: [{ $ref: "#/components/schemas/ClipRef" }, { type: "null" }] }
        layers: { anyOf: [{ $ref: "#/components/schemas/Layers" }, { type: "null" }] }
        rays:
          type: array
          maxItems: 1024
          items: { $ref: "#/components/schemas/Ray" }
        hits: { type: string, enum: [closest, all], default: closest }
        max_hits:
          description: With `hits` `all`, hits reported per ray (default 16).
          anyOf: [{ type: integer, minimum: 1, maximum: 256 }, { type: "null" }]
    NearestRequest:
      type: object
      additionalProperties: false
      required: [points]
      description: Exactly one of pose, clip or layers, as for `deform`.
      properties:
        method: { $ref: "#/components/schemas/Method" }
        pose: { anyOf: [{ $ref: "#/components/schemas/Pose" }, { type: "null" }] }
        clip: { anyOf: [{ $ref: "#/components/schemas/ClipRef" }, { type: "null" }] }
        layers: { anyOf: [{ $ref: "#/components/schemas/Layers" }, { type: "null" }] }
        points:
          type: array
          maxItems: 1024
          items: { $ref: "#/components/schemas/Vec3" }
        max_distance:
          anyOf: [{ type: number, minimum: 0 }, { type: "null" }]
    BoundsRequest:
      type: object
      additionalProperties: false
      description: Exactly one of pose, clip or layers, as for `deform`.
      properties:
        method: { $ref: "#/components/schemas/Method" }
        pose: { anyOf: [{ $ref: "#/components/schemas/Pose" }, { type: "null" }] }
        clip: { anyOf: [{ $ref: "#/components/schemas/ClipRef" }, { type: "null" }] }
        layers: { anyOf: [{ $ref: "#/components/schemas/Layers" }, { type: "null" }] }
    SurfaceHit:
      type: object
      required: [distance, point, normal, triangle, barycentric, joint]
      properties:
        distance: { type: number, minimum: 0 }
        point: { $ref: "#/components/schemas/Vec3" }
        normal:
          allOf: [{ $ref: "#/components/schemas/Vec3" }]
          description: >-
            The unit normal there: the frame's normals interpolated and
            renormalised where the rig has normals, else the triangle's own
            (zero for a triangle of no area).
        triangle:
          type: object
          required: [node, mesh, primitive, index, vertices]
          properties:
            node: { type: integer, minimum: 0 }
            mesh: { type: integer, minimum: 0 }
            primitive: { type: integer, minimum: 0, description: The primitive's index within the mesh. }
            index: { type: integer, minimum: 0, description: The triangle's index within the primitive. }
            vertices:
              type: array
              items: { type: integer, minimum: 0 }
              minItems: 3
              maxItems: 3
              description: Its corners as indices into the frame's vertices (the rig's vertex order, as in SKW1 frames), so a client can draw it from the frame it holds.
        barycentric:
          allOf: [{ $ref: "#/components/schemas/Vec3" }]
          description: For the triangle's three corners, in index order.
        joint:
          type: object
          description: The joint with the largest weight at the point, its corners' weights interpolated.
          required: [index, name]
          properties:
            index: { type: integer, minimum: 0 }
            name: { type: string }
    RaycastAnswer:
      type: object
      required: [rays]
      properties:
        rays:
          type: array
          items:
            type: object
            required: [hit, found, hits]
            properties:
              hit: { type: boolean }
              found: { type: integer, minimum: 0, description: Hits found; more than `hits` holds when `max_hits` cut them. }
              hits:
                type: array
                items: { $ref: "#/components/schemas/SurfaceHit" }
    NearestAnswer:
      type: object
      required: [points]
      properties:
        points:
          type: array
          items:
            anyOf: [{ $ref: "#/components/schemas/SurfaceHit" }, { type: "null" }]
    BoundsAnswer:
      type: object
      required: [bounds, joint_rule, joints]
      properties:
        bounds:
          anyOf:
            - type: object
              required: [min, max]
              properties:
                min: { $ref: "#/components/schemas/Vec3" }
                max: { $ref: "#/components/schemas/Vec3" }
            - type: "null"
        joint_rule: { type: string, enum: [dominant] }
        joints:
          type: array
          items:
            type: object
            required: [index, name, min, max]
            properties:
              index: { type: integer, minimum: 0 }
              name: { type: string }
              min: { $ref: "#/components/schemas/Vec3" }
              max: { $ref: "#/components/schemas/Vec3" }
    Layers:
      type: array
      minItems: 1
      maxItems: 16
      description: >-
        Clip layers blended into one pose (their masks name at most 1,024
        joints together). Override layers are averaged by
        weight per joint; where the weights covering a joint sum to less
        than one the rest pose fills the remainder. Rotations blend by their
        weighted mean on the sphere of rotations (Karcher): the slerp for two
        contributors (rest included); for more, where the mean is unique
        (contributors within about 90°), order-independent and continuous
        in the weights; translations and scales by the weighted mean. Additive layers then add, in order, their
        clip's difference from `reference` in each joint's local frame,
        scaled by the weight. A mask limits a layer to the joints named and
        their descendants. Morph weights blend by the same rule from the
        mesh defaults (masks do not limit them).
      items: { $ref: "#/components/schemas/Layer" }
    Layer:
      type: object
      additionalProperties: false
      required: [clip]
      properties:
        clip: { oneOf: [{ type: string }, { type: integer, minimum: 0 }], description: A clip by name or index. }
        time: { type: number, description: "Seconds; the clip's first key when absent. In playback, the time at the start." }
        weight: { type: number, minimum: 0, maximum: 1, default: 1 }
        additive: { type: boolean, default: false }
        mask:
          type: array
          items: { $ref: "#/components/schemas/JointRef" }
          description: The joints (and their descendants) the layer touches; every joint when absent.
        loop: { type: boolean, description: "Wrap around the clip; default clamp (in playback, the play's `loop`)." }
        reference:
          type: object
          additionalProperties: false
          description: An additive layer's reference pose (only with `additive`).
          properties:
            clip: { oneOf: [{ type: string }, { type: integer, minimum: 0 }], description: "The layer's own clip when absent." }
            time: { type: number, description: "The reference clip's first key when absent." }
    SubdivideRequest:
      type: object
      additionalProperties: false
      required: [joints]
      description: "`levels` or `adaptive`, not both (neither: one level)."
      properties:
        joints:
          type: array
          minItems: 1
          maxItems: 64
          items: { $ref: "#/components/schemas/JointRef" }
        scheme: { enum: ["1:4", "1:3"], default: "1:4" }
        levels: { type: integer, minimum: 1, maximum: 4, default: 1 }
        adaptive:
          type: object
          additionalProperties: false
          required: [max_curvature_deg]
          description: Exactly one of pose or clip gives the test pose.
          properties:
            max_curvature_deg: { type: number, exclusiveMinimum: 0, maximum: 180 }
            pose: { $ref: "#/components/schemas/Pose" }
            clip: { $ref: "#/components/schemas/ClipRef" }
            method: { $ref: "#/components/schemas/Method", description: "Deforms the test pose; default bones_blending." }
            max_triangles: { type: integer, minimum: 1 }
        max_triangles: { type: integer, minimum: 1, description: "Default and maximum: the server's limit." }
        name: { type: string, minLength: 1, maxLength: 200, description: "Default: the source's name and what was done." }
    Derivation:
      type: object
      required: [rig, joints, scheme, mode, levels, stop, connected_by, triangles_before, triangles_after, vertices_before, vertices_after, per_level]
      properties:
        rig: { type: string, description: The source rig's id. }
        joints: { type: array, items: { type: string } }
        scheme: { enum: ["1:4", "1:3"] }
        mode: { enum: [levels, adaptive] }
        levels: { type: integer, description: Levels done. }
        stop: { enum: [levels, converged, budget, max_levels] }
        connected_by: { enum: [bones_blending, dominant] }
        triangles_before: { type: integer }
        triangles_after: { type: integer }
        vertices_before: { type: integer }
        vertices_after: { type: integer }
        max_curvature_deg: { type: number }
        final_curvature_deg: { type: number, description: "Adaptive: the largest curvature the pose adds on the result." }
        per_level:
          type: array
          items:
            type: object
            required: [selected, repaired, triangles, vertices]
            properties:
              selected: { type: integer, description: Triangles refined by the scheme. }
              repaired: { type: integer, description: Neighbours divided to repair T-vertices. }
              triangles: { type: integer }
              vertices: { type: integer }
              max_curvature_deg: { type: number }
    AnalyzeRequest:
      type: object
      additionalProperties: false
      required: [joints]
      description: Exactly one of pose or clip.
      properties:
        pose: { $ref: "#/components/schemas/Pose" }
        clip: { $ref: "#/components/schemas/ClipRef" }
        methods:
          type: array
          minItems: 1
          items: { $ref: "#/components/schemas/Method" }
          default: [lbs, bones_blending, dqs, cor]
          description: "`cor` is in the default only where the rig has centers of rotation."
        joints:
          type: array
          minItems: 1
          maxItems: 64
          items: { $ref: "#/components/schemas/JointRef" }
    Stats:
      type: object
      required: [max, mean, p95]
      properties:
        max: { type: number }
        mean: { type: number }
        p95: { type: number, description: 95th percentile (nearest rank). }
    Analysis:
      type: object
      required: [vertex_count, triangle_count, closed, connected_by, methods]
      properties:
        vertex_count: { type: integer }
        triangle_count: { type: integer }
        closed: { type: boolean, description: "Every welded edge in two triangles, so volume is defined." }
        connected_by: { enum: [bones_blending, dominant] }
        methods:
          type: array
          items:
            type: object
            required: [method, volume, joints]
            properties:
              method: { $ref: "#/components/schemas/Method" }
              volume:
                type: [object, "null"]
                properties:
                  rest: { type: number }
                  posed: { type: number }
                  ratio: { type: number }
              joints:
                type: array
                items:
                  type: object
                  required: [joint, index, vertices, triangles]
                  properties:
                    joint: { type: string }
                    index: { type: integer }
                    vertices: { type: integer, description: Bound to the joint. }
                    triangles: { type: integer, description: Connected to the joint. }
                    curvature_deg: { oneOf: [{ $ref: "#/components/schemas/Stats" }, { type: "null" }] }
                    rest_curvature_deg: { oneOf: [{ $ref: "#/components/schemas/Stats" }, { type: "null" }] }
                    distance_change: { oneOf: [{ $ref: "#/components/schemas/Stats" }, { type: "null" }] }
                    axis_ratio:
                      type: [object, "null"]
                      properties:
                        min: { type: number }
                        mean: { type: number }
    BatchRequest:
      type: object
      additionalProperties: false
      required: [poses]
      properties:
        method: { $ref: "#/components/schemas/Method" }
        normals: { type: boolean, default: false }
        poses:
          type: array
          maxItems: 1024
          items: { $ref: "#/components/schemas/Pose" }
    JsonFrame:
      type: object
      required: [positions]
      properties:
        positions: { type: array, items: { type: number }, description: "x, y, z per vertex, flat." }
        normals: { type: array, items: { type: number } }
    Skw1Frame:
      type: string
      contentEncoding: binary
      description: The `SKW1` frame described at the top of this document.
    StreamMessage:
      description: A client message on /stream (exactly one kind per message).
      oneOf:
        - type: object
          required: [seq]
          properties:
            seq: { type: integer }
            method: { $ref: "#/components/schemas/Method" }
            normals: { type: boolean }
            pose: { $ref: "#/components/schemas/Pose" }
            clip: { $ref: "#/components/schemas/ClipRef" }
            layers: { $ref: "#/components/schemas/Layers" }
        - type: object
          required: [keyframe]
          properties:
            keyframe:
              type: object
              required: [time, pose]
              properties:
                time: { type: number }
                pose: { $ref: "#/components/schemas/Pose" }
        - type: object
          required: [configure]
          properties:
            configure:
              type: object
              properties:
                fps: { type: number, exclusiveMinimum: 0, maximum: 240, default: 60 }
                delay_ms: { type: number, minimum: 0, maximum: 60000, default: 100 }
                method: { $ref: "#/components/schemas/Method" }
                normals: { type: boolean }
                timestamps: { type: boolean, default: false }
        - type: object
          required: [play]
          properties:
            play:
              type: object
              description: Exactly one of clip or layers.
              properties:
                clip: { oneOf: [{ type: string }, { type: integer }] }
                layers: { $ref: "#/components/schemas/Layers" }
                fade_ms: { type: number, minimum: 0, maximum: 60000, default: 0, description: "Crossfade from the clip or layers playing now, each on its own clock (0: a cut)." }
                speed: { type: number, default: 1 }
                loop: { type: boolean, default: true }
                fps: { type: number, default: 60 }
                method: { $ref: "#/components/schemas/Method" }
                normals: { type: boolean }
        - type: object
          required: [stop]
          properties:
            stop: { type: object }
        - type: object
          required: [raycast]
          properties:
            raycast:
              type: object
              required: [rays]
              additionalProperties: false
              properties:
                id: { type: integer, minimum: 0, maximum: 4294967295, description: "Echoed on the answer." }
                rays: { type: array, maxItems: 1024, items: { $ref: "#/components/schemas/Ray" } }
                hits: { type: string, enum: [closest, all], default: closest }
                max_hits: { type: integer, minimum: 1, maximum: 256 }
