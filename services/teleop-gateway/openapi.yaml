openapi: 3.0.3
info:
  title: Ward teleop gateway — operator API
  version: "1"
  description: |
    The operator dashboard's API, served by the teleop gateway (`ward up`,
    `ward teleop-gateway`). Log in with `POST /api/v1/login`; the answer sets
    an HttpOnly, SameSite=Strict cookie `ward_session` that every other
    `/api/v1` call and the WebSocket need (401 otherwise). Roles: `viewer`
    watches; `operator` also drives while holding control and may engage the
    E-stop at any time; `clinician` is an operator who also sees patients'
    vitals (each read is audited; other roles get the vitals rows with
    `value: null, withheld: true`); `admin` may also see vitals, take control
    from another driver and release an E-stop without holding control.

    A user whose password was given to them (the first admin's, or one set
    with `ward user add --temporary`; `must_change_password` in `Me`) gets
    403 `password_change_required` on every call but `me`, `password`,
    `logout` and engaging the E-stop, until they choose their own with
    `POST /api/v1/password`. Units are SI with the unit in
    the field name; `*_at_s` times are on the Ward clock (simulated seconds in
    simulation, Unix seconds in a deployment). Every error is
    `{"error": "<message>", "code": "<code>"}`.

    `x-min-role` on an operation is the least role that may call it: a lower
    role gets 403. State-changing calls carrying an `Origin` header must come
    from the server's own origin (403 `bad_origin` otherwise); the WebSocket
    requires it.
components:
  securitySchemes:
    session:
      type: apiKey
      in: cookie
      name: ward_session
  schemas:
    Error:
      type: object
      required: [error, code]
      properties:
        error: { type: string }
        code: { type: string, example: unauthenticated }
    Me:
      type: object
      required: [user, role, driver, robot, site, must_change_password, sees_vitals]
      properties:
        user: { type: string }
        role: { type: string, enum: [viewer, operator, clinician, admin] }
        driver: { type: boolean, description: this user holds control }
        robot: { type: string }
        site: { type: string }
        must_change_password: { type: boolean, description: "the password was given to this user: they must choose their own (POST /api/v1/password) before anything else" }
        sees_vitals: { type: boolean, description: the role sees patients' vitals }
    Driver:
      type: object
      required: [kind]
      properties:
        kind: { type: string, enum: [human, script, nobody] }
        user: { type: string }
        since_unix_s: { type: number }
    Control:
      type: object
      required: [robot, driver]
      properties:
        robot: { type: string, description: the robot whose lease this is }
        driver: { $ref: "#/components/schemas/Driver" }
    State:
      type: object
      required: [site, robot, now_s, clock, telemetry, telemetry_age_s, driver, lateness, counts, audit]
      properties:
        site: { type: string }
        robot: { type: string }
        now_s: { type: number, nullable: true, description: "Ward clock now, s" }
        clock: { type: string, enum: [sim, unix] }
        telemetry:
          type: object
          nullable: true
          description: The robot's newest telemetry as it reached the operator (the `Telemetry` message of proto/README.md, as JSON)
          properties:
            pose:
              type: object
              properties: { x_m: { type: number }, y_m: { type: number }, theta_rad: { type: number } }
            v_mps: { type: number }
            v_target_mps: { type: number }
            v_plan_mps: { type: number }
            estop: { type: boolean }
        telemetry_age_s: { type: number, nullable: true, description: "Ward-clock age of that telemetry (now − its stamp), s" }
        telemetry_received_ago_s: { type: number, nullable: true, description: "wall time since it arrived, s" }
        downlink_delay_s: { type: number, nullable: true }
        uplink_delay_s: { type: number, nullable: true, description: "applied_at − issued_at of the newest ack, s" }
        driver: { $ref: "#/components/schemas/Driver" }
        v_ref: { type: object, nullable: true }
        last_human_command: { type: object, nullable: true }
        lateness:
          type: object
          required: [late, message]
          properties:
            late: { type: boolean }
            uplink_delay_s: { type: number, nullable: true, description: "how late the newest acknowledged command reached the robot (applied − issued), s" }
            robot_cmd_age_s: { type: number, nullable: true }
            unacked_s: { type: number, nullable: true }
            telemetry_age_s: { type: number, nullable: true }
            message: { type: string }
        predicted:
          type: object
          nullable: true
          description: "the predictive display: where the robot is at now_s, predicted from its newest report along the route at the plan's speed times the pace it has kept over the last 60 s, dwelling at the route's ends"
          required: [at_s, ahead_s, pose, reported_pose, v_mps, goal, route_s_m, dwelling]
          properties:
            at_s: { type: number, description: "Ward clock time predicted for, s" }
            ahead_s: { type: number, description: "how far ahead of the report, s" }
            pose:
              type: object
              properties: { x_m: { type: number }, y_m: { type: number }, theta_rad: { type: number } }
            reported_pose:
              type: object
              description: the pose reported, that the prediction starts from
              properties: { x_m: { type: number }, y_m: { type: number }, theta_rad: { type: number } }
            v_mps: { type: number }
            goal: { type: string }
            route_s_m: { type: number }
            dwelling: { type: boolean }
        prediction_error_m: { type: number, nullable: true, description: "simulation only: the prediction's distance from the true pose, m" }
        counts:
          type: object
          description: messages handled this run; script_sent + human_sent = the numbered commands and E-stops published
          properties:
            telemetry: { type: integer, description: telemetry frames received }
            script_sent: { type: integer }
            script_muted: { type: integer, description: scripted intents not sent because a human held control }
            human_sent: { type: integer }
            acks: { type: integer }
            sensor_readings: { type: integer, description: IoT sensor readings received }
            sensors_ignored: { type: integer, description: readings of sensors beyond the view's bound (1024 sensors) not shown }
            login_throttled: { type: integer, description: login attempts turned away by the limiter (growing delay per address and per address and username) }
            bad_host: { type: integer, description: "requests refused (421) for a Host that is not this server's: an IP address, localhost or --http-allowed-host" }
            policies: { type: integer, description: policy updates received from the learner }
        audit:
          type: object
          required: [run, written, acks_matched, acks_unmatched, failures, durable_timeouts, pruned, acks_pending, head]
          description: the audit writer's counters for this gateway run (rows carry `run`)
          properties:
            run: { type: string }
            written: { type: integer, description: rows written }
            acks_matched: { type: integer, description: "robot acks matched to what they acknowledge: a command's row, or a window of scripted commands" }
            acks_unmatched: { type: integer, description: robot acks of nothing the trail holds (should stay 0) }
            failures: { type: integer, description: events not written (logged in full; should stay 0) }
            durable_timeouts: { type: integer, description: "commands sent before their row was committed (should stay 0)" }
            pruned: { type: integer, description: rows deleted past the retention (whole sealed segments) }
            acks_pending: { type: integer, description: acks of scripted commands matched but not yet in their summary row (written within a minute) }
            head: { type: string, nullable: true, description: "the hash chain's last row, ID:HASH; keep it elsewhere and check it with `ward audit verify --head`" }
    Map:
      type: object
      required: [image, resolution_m, width_px, height_px, origin_m, width_m, height_m, route_m, route_len_m, layout]
      properties:
        image: { type: string, example: /api/v1/map.png }
        resolution_m: { type: number }
        width_px: { type: integer }
        height_px: { type: integer }
        origin_m: { type: array, items: { type: number } }
        width_m: { type: number }
        height_m: { type: number }
        route_m: { type: array, items: { type: array, items: { type: number } } }
        route_len_m: { type: number }
        layout: { type: object, description: sim/maps/ward_layout.yaml as JSON }
    Sensor:
      type: object
      required: [sensor, kind, value, withheld, measured_at_s, age_s, stale]
      properties:
        sensor: { type: string }
        kind: { type: string, enum: [occupancy, door, range, vitals] }
        value: { type: object, nullable: true, description: "the IotReading value (proto/README.md); null when withheld" }
        withheld: { type: boolean, description: "a patient's vitals, which this role may not see" }
        measured_at_s: { type: number }
        age_s: { type: number, nullable: true }
        stale: { type: boolean }
    Presence:
      type: object
      required: [service, instance, alive, since_unix_s]
      properties:
        service: { type: string }
        instance: { type: string }
        alive: { type: boolean }
        since_unix_s: { type: number }
    FleetRobot:
      type: object
      required: [robot, t_s, pose, v_mps, controller, mode, goal, estop, safety, policy_version, downlink_delay_s, received_ago_s, this_gateway, held_here_by]
      properties:
        robot: { type: string }
        t_s: { type: number, description: the robot's stamp on its latest telemetry (Ward clock) }
        pose: { type: object, required: [x_m, y_m, theta_rad], properties: { x_m: { type: number }, y_m: { type: number }, theta_rad: { type: number } } }
        v_mps: { type: number }
        controller: { type: string }
        mode: { type: string }
        goal: { type: string }
        estop: { type: boolean }
        safety: { type: string }
        policy_version: { type: integer, nullable: true }
        downlink_delay_s: { type: number, nullable: true, description: arrival (Ward clock) minus the robot's stamp }
        received_ago_s: { type: number }
        this_gateway: { type: boolean, description: the robot this gateway drives (the others have gateways of their own) }
        held_here_by: { type: string, nullable: true, description: "the user of this dashboard who holds the robot's lease through its own gateway (renewed every 3 s; it lapses 10 s after the renewals stop)" }
    Policy:
      type: object
      required: [version, history, rollout]
      properties:
        version: { type: integer, nullable: true }
        history:
          type: array
          items:
            type: object
            properties:
              version: { type: integer }
              received_unix_s: { type: number }
              updates: { type: integer }
              transitions: { type: integer }
              episodes: { type: integer }
              avg_reward: { type: number }
              avg_q: { type: number }
              critic_loss: { type: number }
        rollout:
          description: The learner's staged rollout (a fleet with a canary); empty fields without one.
          type: object
          required: [canary, fleet_version, candidate, steps]
          properties:
            canary: { type: string, nullable: true }
            fleet_version: { type: integer, nullable: true, description: the version every robot drives }
            candidate: { type: integer, nullable: true, description: the version on trial at the canary }
            steps:
              type: array
              description: latest steps, oldest first (every step is also in the audit trail, kind `rollout`)
              items:
                type: object
                required: [t_s, version, canary, step, detail]
                properties:
                  t_s: { type: number }
                  version: { type: integer }
                  canary: { type: string }
                  step: { type: string, enum: [offered, in_use, watch_restarted, promoted, rolled_back] }
                  detail: { type: string }
                  fleet_version: { type: integer, nullable: true }
                  candidate: { type: integer, nullable: true }
    AuditRow:
      type: object
      required: [id, run, wall_unix_s, user, kind, action, outcome]
      properties:
        id: { type: integer }
        run: { type: string }
        wall_unix_s: { type: number }
        user: { type: string }
        role: { type: string, nullable: true }
        kind: { type: string, description: "command | estop | control | login | vitals | authority | rollout (a step of the learner's staged rollout, by user `learner`) | script (a window of scripted commands, or its summary) | ack (the robot's acks of one window) | seal (closes a retention segment)" }
        action: { type: string }
        detail: { type: string, nullable: true }
        key: { type: string, nullable: true }
        seq: { type: integer, nullable: true }
        seq_last: { type: integer, nullable: true, description: the last number a window of scripted commands (or its acks) covers }
        count: { type: integer, nullable: true, description: how many commands (or acks) a summary stands for }
        sent_at_s: { type: number, nullable: true }
        applied_at_s: { type: number, nullable: true, description: when the robot applied it (from its ack) }
        acked_at_s: { type: number, nullable: true }
        delay_s: { type: number, nullable: true, description: applied_at_s − sent_at_s }
        outcome: { type: string, description: "sent | applied | rejected: … | refused: … | ok | failed | throttled" }
    Accepted:
      type: object
      required: [seq, issued_at_s, key, status]
      properties:
        seq: { type: integer, description: envelope sequence number; the robot's ack names it }
        issued_at_s: { type: number }
        key: { type: string, description: the Zenoh key it was published on }
        status: { type: string }
  responses:
    Unauthenticated:
      description: no valid session cookie
      content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } }
    Forbidden:
      description: the role may not do this, or the Origin is not accepted
      content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } }
    Conflict:
      description: another user holds control, or this user does not
      content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } }
    BadRequest:
      description: malformed body or value out of range
      content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } }
    Unavailable:
      description: the gateway cannot send now (e.g. it has not learnt the Ward clock yet)
      content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } }
    Accepted:
      description: published towards the robot; its ack is added to the audit trail
      content: { application/json: { schema: { $ref: "#/components/schemas/Accepted" } } }
security:
  - session: []
paths:
  /:
    get:
      summary: The dashboard page (shows a login form without a session)
      security: []
      responses:
        "200": { description: HTML page, content: { text/html: {} } }
  /assets/{file}:
    get:
      summary: The page's script, styles and the vendored uPlot
      security: []
      parameters:
        - { name: file, in: path, required: true, schema: { type: string, enum: [app.js, app.css, uPlot.iife.min.js, uPlot.min.css] }, example: app.js }
      responses:
        "200": { description: the asset, content: { text/javascript: {}, text/css: {} } }
        "404": { description: no such asset, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /healthz:
    get:
      summary: Liveness of the gateway's HTTP side
      security: []
      responses:
        "200": { description: "`ok`", content: { text/plain: {} } }
  /api/v1/login:
    post:
      summary: Log in; sets the session cookie
      security: []
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              required: [username, password]
              properties: { username: { type: string }, password: { type: string } }
      responses:
        "200":
          description: logged in; `Set-Cookie ward_session=…; HttpOnly; SameSite=Strict`
          content: { application/json: { schema: { $ref: "#/components/schemas/Me" } } }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { description: wrong username or password, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "415": { description: body is not JSON, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "422": { description: JSON of the wrong shape, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "429": { description: "too many attempts (30 per minute per address; after 3 failures of one user from one address, a wait doubling from 1 s to 5 min); `Retry-After` says when", content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/v1/password:
    post:
      summary: Change one's own password; every session of the user ends and the answer sets a fresh cookie
      x-min-role: viewer
      requestBody:
        required: true
        content:
          application/json:
            schema:
              type: object
              additionalProperties: false
              required: [current, new]
              properties:
                current: { type: string }
                new: { type: string, minLength: 8, description: "at least 8 characters, not the current password" }
      responses:
        "200":
          description: changed; `Set-Cookie ward_session=…` (the old session has ended)
          content: { application/json: { schema: { $ref: "#/components/schemas/Me" } } }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { description: "the current password is wrong (`bad_credentials`), or the request came from a foreign origin", content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "415": { description: body is not JSON, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "422": { description: JSON of the wrong shape, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "429": { description: "too many wrong passwords (the login limiter); `Retry-After` says when", content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
  /api/v1/logout:
    post:
      summary: End the session (releases control if this was the user's last session)
      x-min-role: viewer
      responses:
        "204": { description: logged out; the cookie is cleared }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/me:
    get:
      summary: Who is logged in
      x-min-role: viewer
      responses:
        "200": { description: the user, content: { application/json: { schema: { $ref: "#/components/schemas/Me" } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/state:
    get:
      summary: The robot as the operator sees it now, its age, who drives, and whether commands are late
      x-min-role: viewer
      responses:
        "200": { description: state, content: { application/json: { schema: { $ref: "#/components/schemas/State" } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/map:
    get:
      summary: The floor map's geometry, the route and the ward layout (doors, beacons, bed, zones)
      x-min-role: viewer
      responses:
        "200": { description: map, content: { application/json: { schema: { $ref: "#/components/schemas/Map" } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/map.png:
    get:
      summary: The occupancy grid as a PNG (top row = largest y)
      x-min-role: viewer
      responses:
        "200": { description: PNG, content: { image/png: {} } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/fleet:
    get:
      summary: Every robot's latest telemetry as it reached this gateway (position, state, controller, policy version, how late), by robot id
      x-min-role: viewer
      responses:
        "200": { description: fleet, content: { application/json: { schema: { type: array, items: { $ref: "#/components/schemas/FleetRobot" } } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/sensors:
    get:
      summary: Newest reading of every IoT sensor, with its age and staleness (> 3 s)
      x-min-role: viewer
      responses:
        "200": { description: sensors, content: { application/json: { schema: { type: array, items: { $ref: "#/components/schemas/Sensor" } } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/presence:
    get:
      summary: Services seen through their Zenoh liveliness tokens
      x-min-role: viewer
      responses:
        "200": { description: presence, content: { application/json: { schema: { type: array, items: { $ref: "#/components/schemas/Presence" } } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/policy:
    get:
      summary: The learner's newest policy version and the training curve (stats per version)
      x-min-role: viewer
      responses:
        "200": { description: policy, content: { application/json: { schema: { $ref: "#/components/schemas/Policy" } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
  /api/v1/audit:
    get:
      summary: The audit trail, newest first
      x-min-role: operator
      parameters:
        - { name: limit, in: query, schema: { type: integer, minimum: 1, maximum: 10000, default: 100 } }
        - { name: user, in: query, schema: { type: string } }
        - { name: humans, in: query, description: leave out the scripted operator, schema: { type: boolean, default: false } }
      responses:
        "200": { description: rows, content: { application/json: { schema: { type: array, items: { $ref: "#/components/schemas/AuditRow" } } } } }
        "400": { description: bad query, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
  /api/v1/control/take:
    post:
      summary: Take control of the robot (one driver at a time; the scripted operator yields)
      description: "With `robot`, the lease of another robot of the fleet, held by that robot's own gateway: the user there is `<user>@<this gateway's robot>`, this gateway renews the lease while the user has a session, and it lapses 10 s after the renewals stop. 503 if that gateway does not answer within 4 s."
      x-min-role: operator
      parameters:
        - { name: force, in: query, description: "admin only, take it from another driver", schema: { type: boolean, default: false } }
        - { name: robot, in: query, description: "another robot of the fleet, driven through its own gateway (which holds its lease and sends the command); none: this gateway's robot", schema: { type: string } }
      responses:
        "200": { description: you drive, content: { application/json: { schema: { $ref: "#/components/schemas/Control" } } } }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
        "409": { $ref: "#/components/responses/Conflict" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /api/v1/control/release:
    post:
      summary: Give control back (the holder, or an admin)
      x-min-role: viewer
      parameters:
        - { name: robot, in: query, description: "another robot of the fleet, driven through its own gateway (which holds its lease and sends the command); none: this gateway's robot", schema: { type: string } }
      responses:
        "200": { description: released, content: { application/json: { schema: { $ref: "#/components/schemas/Control" } } } }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "409": { $ref: "#/components/responses/Conflict" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /api/v1/cmd/speed:
    post:
      summary: Speed setpoint, m/s (0 … 1.5; the robot's zone limits still apply)
      x-min-role: operator
      x-needs-control: true
      parameters:
        - { name: robot, in: query, description: "another robot of the fleet, driven through its own gateway (which holds its lease and sends the command); none: this gateway's robot", schema: { type: string } }
      requestBody:
        required: true
        content:
          application/json:
            schema: { type: object, required: [v_mps], properties: { v_mps: { type: number, minimum: 0, maximum: 1.5 } } }
            example: { v_mps: 0.4 }
      responses:
        "202": { $ref: "#/components/responses/Accepted" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
        "409": { $ref: "#/components/responses/Conflict" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /api/v1/cmd/stop:
    post:
      summary: Controlled stop (speed 0; not an E-stop)
      x-min-role: operator
      x-needs-control: true
      parameters:
        - { name: robot, in: query, description: "another robot of the fleet, driven through its own gateway (which holds its lease and sends the command); none: this gateway's robot", schema: { type: string } }
      responses:
        "202": { $ref: "#/components/responses/Accepted" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
        "409": { $ref: "#/components/responses/Conflict" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /api/v1/cmd/mode:
    post:
      summary: Driving mode
      x-min-role: operator
      x-needs-control: true
      parameters:
        - { name: robot, in: query, description: "another robot of the fleet, driven through its own gateway (which holds its lease and sends the command); none: this gateway's robot", schema: { type: string } }
      requestBody:
        required: true
        content:
          application/json:
            schema: { type: object, required: [mode], properties: { mode: { type: string, enum: [manual, assisted, autonomous] } } }
            example: { mode: assisted }
      responses:
        "202": { $ref: "#/components/responses/Accepted" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
        "409": { $ref: "#/components/responses/Conflict" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /api/v1/cmd/goal:
    post:
      summary: Destination, A (reception) or B (cardiology)
      x-min-role: operator
      x-needs-control: true
      parameters:
        - { name: robot, in: query, description: "another robot of the fleet, driven through its own gateway (which holds its lease and sends the command); none: this gateway's robot", schema: { type: string } }
      requestBody:
        required: true
        content:
          application/json:
            schema: { type: object, required: [goal], properties: { goal: { type: string, enum: [a, b] } } }
            example: { goal: b }
      responses:
        "202": { $ref: "#/components/responses/Accepted" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
        "409": { $ref: "#/components/responses/Conflict" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /api/v1/estop:
    post:
      summary: Engage (any operator) or release (the driver or an admin) the E-stop; Zenoh express, real-time priority
      description: "`robot` names who it is for: none, the robot this dashboard drives; a robot id of the fleet view; or `all`, this dashboard's robot and every robot of the fleet view, one message (and one audit row) each, the answer being this robot's. An engage may go to any of them; a release goes to one robot (400 for `all`): another robot's release is relayed to that robot's own gateway, which seals and sends it if the user holds its lease there. A robot the fleet view does not know is refused (400)."
      x-min-role: operator
      requestBody:
        required: true
        content:
          application/json:
            schema: { type: object, required: [engaged], properties: { engaged: { type: boolean }, reason: { type: string, maxLength: 128 }, robot: { type: string, description: "a robot id, or `all`; default: this dashboard's robot" } } }
            example: { engaged: true, reason: conformance test }
      responses:
        "202": { $ref: "#/components/responses/Accepted" }
        "400": { $ref: "#/components/responses/BadRequest" }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
        "409": { $ref: "#/components/responses/Conflict" }
        "503": { $ref: "#/components/responses/Unavailable" }
  /api/v1/ws:
    get:
      summary: "Live frames: `tick` (every telemetry frame, 10 Hz) and `slow` (1 Hz: state, sensors, presence, policy)"
      description: WebSocket upgrade; needs the session cookie and an Origin of this server. Closes with code 4401 when the session ends.
      x-min-role: viewer
      responses:
        "101": { description: switching to the WebSocket protocol }
        "400": { description: not a WebSocket upgrade request, content: { application/json: { schema: { $ref: "#/components/schemas/Error" } } } }
        "401": { $ref: "#/components/responses/Unauthenticated" }
        "403": { $ref: "#/components/responses/Forbidden" }
