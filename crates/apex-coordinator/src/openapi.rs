//! The OpenAPI 3.1 description of API v1, generated from [`ROUTES`] — the
//! same table the tests check against the router — and committed as
//! `api/openapi.json` (a test fails when that file is out of date; run it
//! with `APEX_UPDATE_OPENAPI=1` to rewrite it).

use serde_json::{json, Map, Value};

/// One operation of the API.
#[derive(Clone, Copy, Debug)]
pub struct Route {
    pub method: &'static str,
    /// With `{id}`-style parameters.
    pub path: &'static str,
    pub summary: &'static str,
    /// Roles allowed; empty: no token needed.
    pub roles: &'static [&'static str],
    /// The `apex_proto` type of the JSON body, if any.
    pub request: Option<&'static str>,
    /// Success status and the `apex_proto` type (or media type) of its body.
    pub status: u16,
    pub response: Response,
}

#[derive(Clone, Copy, Debug)]
pub enum Response {
    Json(&'static str),
    JsonList(&'static str),
    Text(&'static str),
    EventStream(&'static str),
    /// No body (204).
    Empty,
}

const VIEWER: &[&str] = &["viewer", "submitter", "admin"];
const SUBMITTER: &[&str] = &["submitter", "admin"];
const WORKER: &[&str] = &["worker", "admin"];
const ADMIN: &[&str] = &["admin"];
/// The holder of `APEX_ADMIN_TOKEN` only.
const OPERATOR: &[&str] = &["operator"];

/// Every route the coordinator serves.
pub const ROUTES: &[Route] = &[
    Route {
        method: "post",
        path: "/api/v1/jobs",
        summary: "Submit a job (validated in full before anything is stored)",
        roles: SUBMITTER,
        request: Some("JobSubmission"),
        status: 201,
        response: Response::Json("JobView"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs",
        summary: "List the team's jobs, newest first; `?status=running,paused` filters",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::JsonList("JobView"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}",
        summary: "One job with its progress",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Json("JobView"),
    },
    Route {
        method: "delete",
        path: "/api/v1/jobs/{id}",
        summary: "Delete a finished job with its candidates and history (frees its share of the team's stored evaluations; not finished: 409)",
        roles: SUBMITTER,
        request: None,
        status: 204,
        response: Response::Empty,
    },
    Route {
        method: "post",
        path: "/api/v1/jobs/{id}/cancel",
        summary: "Cancel a job",
        roles: SUBMITTER,
        request: None,
        status: 200,
        response: Response::Json("JobView"),
    },
    Route {
        method: "post",
        path: "/api/v1/jobs/{id}/pause",
        summary: "Pause a job: its candidates are not leased",
        roles: SUBMITTER,
        request: None,
        status: 200,
        response: Response::Json("JobView"),
    },
    Route {
        method: "post",
        path: "/api/v1/jobs/{id}/resume",
        summary: "Resume a paused job",
        roles: SUBMITTER,
        request: None,
        status: 200,
        response: Response::Json("JobView"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/front",
        summary: "The current Pareto front, raw and normalised",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Json("FrontView"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/history",
        summary: "One row per evaluated generation; `?since=G` only those from generation G on",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::JsonList("GenerationView"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/evaluations/{candidate}",
        summary: "One candidate and its evaluation",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Json("EvaluationView"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/solutions/{candidate}/timeseries",
        summary: "The re-simulated time series of a corner solution",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("text/csv"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/plots/front.svg",
        summary: "The front as SVG, its axes fitted to the front (corner: normalised w1–w2; the baseline at (1, 1) drawn on the frame's edge, marked off scale, when outside them); one `circle.hotspot[data-candidate]` per place a point is drawn, none covering another point's centre",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/plots/hypervolume.svg",
        summary: "Hypervolume and feasible share against generation, as SVG",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/solutions/{candidate}/plots/track_map.svg",
        summary: "The solution's path on the track map against the baseline (corner only), as SVG",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/solutions/{candidate}/plots/time_histories.svg",
        summary: "The solution's driver actions and motion states against the baseline (corner only), as SVG",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/solutions/{candidate}/plots/gg_diagram.svg",
        summary: "The solution's gg-diagram against the baseline (corner only), as SVG",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/solutions/{candidate}/variables",
        summary: "The solution's decision variables against the baseline and the bounds",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::JsonList("VariableRow"),
    },
    Route {
        method: "get",
        path: "/api/v1/problems",
        summary: "Every problem a job may name: objectives and metrics with units (and the baseline's values), decision variables with units, bounds and kind",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::JsonList("ProblemView"),
    },
    Route {
        method: "get",
        path: "/api/v1/jobs/{id}/events",
        summary: "Server-sent `progress` events until the job ends",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::EventStream("ProgressEvent"),
    },
    Route {
        method: "post",
        path: "/api/v1/workers",
        summary: "Register a worker (one evaluating with another `evaluation_version` than this coordinator: 409)",
        roles: WORKER,
        request: Some("WorkerRegistration"),
        status: 201,
        response: Response::Json("WorkerRegistered"),
    },
    Route {
        method: "post",
        path: "/api/v1/laps",
        summary: "Submit a lap: the circuit split into sections, each an ordinary `section` job run one after another, the chosen solutions chained into one lap (docs/lap.md)",
        roles: SUBMITTER,
        request: Some("LapSubmission"),
        status: 201,
        response: Response::Json("LapView"),
    },
    Route {
        method: "get",
        path: "/api/v1/laps",
        summary: "List the team's laps, newest first",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::JsonList("LapView"),
    },
    Route {
        method: "get",
        path: "/api/v1/laps/{id}",
        summary: "One lap with its sections and progress",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Json("LapView"),
    },
    Route {
        method: "get",
        path: "/api/v1/laps/{id}/result",
        summary: "A completed lap's report (the `lap.json` of `apex lap optimize`); not completed: 409",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Json("LapReport"),
    },
    Route {
        method: "post",
        path: "/api/v1/laps/{id}/pause",
        summary: "Pause a lap and its current section's job",
        roles: SUBMITTER,
        request: None,
        status: 200,
        response: Response::Json("LapView"),
    },
    Route {
        method: "post",
        path: "/api/v1/laps/{id}/resume",
        summary: "Resume a paused lap",
        roles: SUBMITTER,
        request: None,
        status: 200,
        response: Response::Json("LapView"),
    },
    Route {
        method: "post",
        path: "/api/v1/laps/{id}/cancel",
        summary: "Cancel a lap and its current section's job",
        roles: SUBMITTER,
        request: None,
        status: 200,
        response: Response::Json("LapView"),
    },
    Route {
        method: "get",
        path: "/api/v1/laps/{id}/plots/map.svg",
        summary: "The circuit with the lap's sections, coloured by the time each done section gained",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/laps/{id}/plots/fronts.svg",
        summary: "The final front of each done section, as SVG",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/laps/{id}/plots/speed.svg",
        summary: "A completed lap's speed against distance, with the baseline and the QSS bound; not completed: 409",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::Text("image/svg+xml"),
    },
    Route {
        method: "get",
        path: "/api/v1/workers",
        summary: "The team's own workers, and the fleet-wide ones as anonymous capacity (the admin team sees all)",
        roles: VIEWER,
        request: None,
        status: 200,
        response: Response::JsonList("WorkerView"),
    },
    Route {
        method: "post",
        path: "/api/v1/workers/{id}/lease",
        summary:
            "Lease a batch of candidates, long-polling up to `wait_ms` (and no longer than the coordinator's `--max-lease-wait-ms`); 204 when there was nothing",
        roles: WORKER,
        request: Some("LeaseRequest"),
        status: 200,
        response: Response::Json("LeaseGrant"),
    },
    Route {
        method: "delete",
        path: "/api/v1/workers/{id}",
        summary: "Deregister a cleanly stopped worker with its finished leases (still holding a lease: 409)",
        roles: WORKER,
        request: None,
        status: 204,
        response: Response::Empty,
    },
    Route {
        method: "post",
        path: "/api/v1/workers/{id}/heartbeat",
        summary: "The worker is alive; extend these leases",
        roles: WORKER,
        request: Some("Heartbeat"),
        status: 200,
        response: Response::Json("HeartbeatAck"),
    },
    Route {
        method: "post",
        path: "/api/v1/leases/{id}/report",
        summary: "Report results under a lease, exactly once (late or repeated: 409)",
        roles: WORKER,
        request: Some("ReportRequest"),
        status: 200,
        response: Response::Json("ReportAck"),
    },
    Route {
        method: "post",
        path: "/api/v1/leases/{id}/release",
        summary: "Hand the lease's unreported candidates back",
        roles: WORKER,
        request: Some("ReleaseRequest"),
        status: 200,
        response: Response::Json("ReleaseAck"),
    },
    Route {
        method: "post",
        path: "/api/v1/tokens",
        summary: "Create a team token (the secret is shown once), optionally expiring",
        roles: ADMIN,
        request: Some("TokenRequest"),
        status: 201,
        response: Response::Json("TokenCreated"),
    },
    Route {
        method: "get",
        path: "/api/v1/tokens",
        summary: "The team's tokens (every team's for the operator): role, label, expiry, last use, revocation; never the secrets",
        roles: ADMIN,
        request: None,
        status: 200,
        response: Response::JsonList("TokenView"),
    },
    Route {
        method: "delete",
        path: "/api/v1/tokens/{id}",
        summary: "Revoke a token: refused with 401 from its next request (other coordinators: within 2 s)",
        roles: ADMIN,
        request: None,
        status: 200,
        response: Response::Json("TokenView"),
    },
    Route {
        method: "get",
        path: "/api/v1/teams",
        summary: "Fair-share weight, limits and usage of every team (the operator) or of the caller's own",
        roles: ADMIN,
        request: None,
        status: 200,
        response: Response::JsonList("TeamView"),
    },
    Route {
        method: "patch",
        path: "/api/v1/teams/{id}",
        summary: "Set a team's weight and limits; fields left out keep their value",
        roles: OPERATOR,
        request: Some("TeamLimitsUpdate"),
        status: 200,
        response: Response::Json("TeamView"),
    },
    Route {
        method: "get",
        path: "/healthz",
        summary: "The process is up",
        roles: &[],
        request: None,
        status: 200,
        response: Response::Text("text/plain"),
    },
    Route {
        method: "get",
        path: "/readyz",
        summary: "The database is reachable",
        roles: &[],
        request: None,
        status: 200,
        response: Response::Text("text/plain"),
    },
    Route {
        method: "get",
        path: "/metrics",
        summary: "Prometheus text: evaluations, queue depth, leases expired, workers alive",
        roles: &[],
        request: None,
        status: 200,
        response: Response::Text("text/plain"),
    },
];

fn schema_ref(name: &str) -> Value {
    json!({ "$ref": format!("#/components/schemas/{name}") })
}

fn problem_response(description: &str) -> Value {
    json!({
        "description": description,
        "content": { "application/problem+json": { "schema": schema_ref("ProblemDetails") } }
    })
}

/// A problem answer that carries a header (`Retry-After`, `WWW-Authenticate`).
fn problem_with_header(description: &str, header: &str, about: &str, schema: Value) -> Value {
    let mut r = problem_response(description);
    r["headers"] = json!({ header: { "description": about, "schema": schema } });
    r
}

fn operation(r: &Route) -> Value {
    let mut op = Map::new();
    op.insert("summary".into(), json!(r.summary));
    let id = format!(
        "{}{}",
        r.method,
        r.path
            .split('/')
            .filter(|s| !s.is_empty() && *s != "api" && *s != "v1")
            .map(|s| {
                let s = s.trim_matches(|c| c == '{' || c == '}');
                let mut c = s.chars();
                c.next()
                    .map(|f| f.to_uppercase().collect::<String>() + c.as_str())
                    .unwrap_or_default()
            })
            .collect::<String>()
    );
    op.insert("operationId".into(), json!(id));
    if !r.roles.is_empty() {
        op.insert("security".into(), json!([{ "bearer": [] }]));
        op.insert("x-roles".into(), json!(r.roles));
    }
    let params: Vec<Value> = r
        .path
        .split('/')
        .filter(|s| s.starts_with('{'))
        .map(|s| {
            let name = s.trim_matches(|c| c == '{' || c == '}');
            let schema = if name == "candidate" {
                json!({ "type": "integer", "minimum": 0, "maximum": u64::MAX })
            } else if name == "name" {
                json!({ "type": "string" })
            } else {
                json!({ "type": "string", "format": "uuid" })
            };
            json!({ "name": name, "in": "path", "required": true, "schema": schema })
        })
        .chain((r.method == "get" && r.path == "/api/v1/jobs").then(|| {
            json!({ "name": "status", "in": "query", "required": false,
                        "description": "comma-separated job statuses (an unknown one: 400)",
                        "schema": { "type": "string",
                                    "pattern": "^,*(?:(?:queued|running|paused|completed|cancelled|failed)(?:,+|$))*$" } })
        }))
        .chain((r.path == "/api/v1/jobs/{id}/history").then(|| {
            json!({ "name": "since", "in": "query", "required": false,
                        "description": "only the generations from this one on",
                        "schema": { "type": "integer", "minimum": 0, "maximum": u64::MAX } })
        }))
        .collect();
    if !params.is_empty() {
        op.insert("parameters".into(), Value::Array(params));
    }
    if let Some(body) = r.request {
        op.insert(
            "requestBody".into(),
            json!({ "required": true,
                    "content": { "application/json": { "schema": schema_ref(body) } } }),
        );
    }
    let ok = match r.response {
        Response::Json(t) => json!({ "description": "success",
            "content": { "application/json": { "schema": schema_ref(t) } } }),
        Response::JsonList(t) => json!({ "description": "success",
            "content": { "application/json": { "schema": { "type": "array", "items": schema_ref(t) } } } }),
        Response::Text(media) => json!({ "description": "success",
            "content": { media: { "schema": { "type": "string" } } } }),
        // Server-sent events: before OpenAPI 3.2, `schema` describes each
        // event (its fields `event`, `data`, …); `data` is JSON of the type.
        Response::EventStream(t) => json!({
            "description": format!("`progress` events until the job ends, each `data` a {t} (JSON); keep-alive comments between"),
            "content": { "text/event-stream": { "schema": {
                "type": "object",
                "required": ["event", "data"],
                "properties": {
                    "event": { "const": "progress" },
                    "data": {
                        "type": "string",
                        "contentMediaType": "application/json",
                        "contentSchema": schema_ref(t)
                    }
                }
            } } }
        }),
        Response::Empty => json!({ "description": "done; no body" }),
    };
    let mut responses = Map::new();
    responses.insert(r.status.to_string(), ok);
    if r.path.ends_with("/lease") {
        responses.insert(
            "204".into(),
            json!({ "description": "nothing to do within wait_ms" }),
        );
    }
    let has_ids = r.path.contains('{');
    let lists_jobs = r.method == "get" && r.path == "/api/v1/jobs";
    let bad_request = [
        r.request.map(|_| "`/problems/invalid-json`: the body is not JSON (NaN and Infinity included)"),
        has_ids.then_some("`/problems/invalid-id`: an id of the path is not a UUID (a candidate: not a non-negative integer)"),
        lists_jobs.then_some("`/problems/invalid-query`: an unknown query parameter or status"),
    ];
    let bad_request: Vec<&str> = bad_request.into_iter().flatten().collect();
    if !bad_request.is_empty() {
        responses.insert("400".into(), problem_response(&bad_request.join("; or ")));
    }
    if r.request.is_some() {
        responses.insert(
            "413".into(),
            problem_response("the body is over MAX_BODY_BYTES (1 MiB)"),
        );
        responses.insert(
            "415".into(),
            problem_response("the body is not `application/json`"),
        );
    }
    let simulates = r.path.contains("/solutions/");
    let unprocessable = [
        r.request.map(|_| "well-formed but invalid: an unknown or missing field, a value out of its range, an unknown problem or its options (the detail names the field)"),
        simulates.then_some("`/problems/not-a-simulation`: the job's problem is not a drive on a track (a benchmark); or `/problems/simulation-failed`"),
    ];
    let unprocessable: Vec<&str> = unprocessable.into_iter().flatten().collect();
    if !unprocessable.is_empty() {
        responses.insert("422".into(), problem_response(&unprocessable.join("; or ")));
    }
    if !r.roles.is_empty() {
        let retry_after = |what: &str| {
            problem_with_header(
                what,
                "Retry-After",
                "seconds until a retry may succeed",
                json!({ "type": "integer", "minimum": 1 }),
            )
        };
        responses.insert(
            "401".into(),
            problem_with_header(
                "no token, or an unknown, revoked or expired one",
                "WWW-Authenticate",
                "the scheme wanted: `Bearer realm=\"apex\"`",
                json!({ "type": "string" }),
            ),
        );
        let forbidden = if r.method == "post" && r.path == "/api/v1/jobs" {
            "the token's role may not submit; or `/problems/limit-exceeded`: the job's estimated cost is over the team's `max_job_cost`, or its budget over what is left of `max_stored_evaluations` (members `limit`, `current`, `requested`, `maximum`); nothing stored"
        } else if r.path.starts_with("/api/v1/workers/{id}") || r.path.starts_with("/api/v1/leases")
        {
            "the token's role may not do this, or the worker was registered with another token"
        } else {
            "the token's role may not do this"
        };
        responses.insert("403".into(), problem_response(forbidden));
        let too_many = if r.method == "post" && r.path == "/api/v1/jobs" {
            "`/problems/limit-exceeded`: the team has `max_active_jobs` unfinished jobs, or the job's budget is over what is left of `max_queued_evaluations` (members `limit`, `current`, `requested`, `maximum`); nothing stored. Or too many failed authentications from this address"
        } else if r.path.ends_with("/events") {
            "the token has as many event streams open as it may, or too many failed authentications from this address"
        } else {
            "too many failed authentications from this address"
        };
        responses.insert("429".into(), retry_after(too_many));
        let unavailable = if r.method == "post" && r.path == "/api/v1/jobs" {
            "the database is unavailable, or the problem's set-up (the corner's baseline simulation) did not finish in time; nothing stored"
        } else {
            "the database is unavailable"
        };
        responses.insert("503".into(), retry_after(unavailable));
    }
    if r.path.contains('{') {
        responses.insert(
            "404".into(),
            problem_response("no such id (or another team's)"),
        );
    }
    if r.path.starts_with("/api/v1/leases")
        || r.path.ends_with("/cancel")
        || r.path.ends_with("/pause")
        || r.path.ends_with("/resume")
        || (r.method == "delete" && r.path == "/api/v1/jobs/{id}")
        || (r.method == "delete" && r.path == "/api/v1/workers/{id}")
    {
        responses.insert(
            "409".into(),
            problem_response(
                "late or repeated report, lease not held, or an illegal status change",
            ),
        );
    }
    if r.method == "post" && r.path == "/api/v1/workers/{id}/lease" {
        responses.insert(
            "409".into(),
            problem_response(
                "the worker evaluates with another evaluation version than this coordinator: no new work",
            ),
        );
    }
    if r.method == "post" && r.path == "/api/v1/workers" {
        responses.insert(
            "409".into(),
            problem_response(
                "the worker id was registered by another credential, or the worker evaluates with another evaluation version",
            ),
        );
    }
    // Every answer carries the request's id (`startup::REQUEST_ID`).
    for response in responses.values_mut() {
        if let Some(r) = response.as_object_mut() {
            let headers = r.entry("headers").or_insert_with(|| json!({}));
            headers["x-request-id"] = json!({ "$ref": "#/components/headers/RequestId" });
        }
    }
    op.insert("responses".into(), Value::Object(responses));
    Value::Object(op)
}

/// Every type of the wire with a schema of its own, derived from the type
/// itself (`utoipa::ToSchema` on the `apex_proto` types, and on the
/// `apex_problems`, `apex_opt` and `apex_sim` types they carry), with the
/// types each refers to.
fn component_schemas() -> Map<String, Value> {
    use apex_proto::*;
    use utoipa::openapi::{schema::Schema, RefOr};
    use utoipa::ToSchema;
    fn add<T: ToSchema>(all: &mut Vec<(String, RefOr<Schema>)>) {
        all.push((T::name().into_owned(), T::schema()));
        T::schemas(all);
    }
    let mut all = Vec::new();
    add::<JobSubmission>(&mut all);
    add::<JobView>(&mut all);
    add::<FrontView>(&mut all);
    add::<GenerationView>(&mut all);
    add::<EvaluationView>(&mut all);
    add::<ProgressEvent>(&mut all);
    add::<WorkerRegistration>(&mut all);
    add::<WorkerRegistered>(&mut all);
    add::<WorkerView>(&mut all);
    add::<LeaseRequest>(&mut all);
    add::<LeaseGrant>(&mut all);
    add::<Heartbeat>(&mut all);
    add::<HeartbeatAck>(&mut all);
    add::<ReportRequest>(&mut all);
    add::<ReportAck>(&mut all);
    add::<ReleaseRequest>(&mut all);
    add::<ReleaseAck>(&mut all);
    add::<VariableRow>(&mut all);
    add::<TokenRequest>(&mut all);
    add::<TokenCreated>(&mut all);
    add::<TokenView>(&mut all);
    add::<TeamView>(&mut all);
    add::<TeamLimitsUpdate>(&mut all);
    add::<LapSubmission>(&mut all);
    add::<LapView>(&mut all);
    add::<apex_problems::lap::LapReport>(&mut all);
    add::<ProblemView>(&mut all);
    add::<ProblemDetails>(&mut all);
    let mut schemas = Map::new();
    for (name, schema) in all {
        let value = serde_json::to_value(&schema).unwrap_or(Value::Null);
        schemas.insert(name, value);
    }
    schemas.sort_keys();
    // The problem names the registry knows: an unknown one is refused (422).
    if let Some(name) = schemas
        .get_mut("ProblemRef")
        .and_then(|s| s.pointer_mut("/properties/name"))
    {
        name["enum"] = json!(apex_problems::names());
    }
    schemas
}

/// The whole document.
pub fn document() -> Value {
    let mut paths = Map::new();
    for r in ROUTES {
        let entry = paths
            .entry(r.path.to_owned())
            .or_insert_with(|| Value::Object(Map::new()));
        if let Value::Object(m) = entry {
            m.insert(r.method.to_owned(), operation(r));
        }
    }
    let schemas = component_schemas();
    json!({
        "openapi": "3.1.0",
        "info": {
            "title": "Apex coordinator",
            "version": "1",
            "description": "REST API v1 of the Apex coordinator: jobs, workers, leases, tokens. Bearer tokens; errors are application/problem+json."
        },
        "paths": Value::Object(paths),
        "components": {
            "securitySchemes": { "bearer": { "type": "http", "scheme": "bearer" } },
            "headers": { "RequestId": {
                "description": "the request's id: the client's own `x-request-id` (at most 128 visible ASCII characters), else a fresh UUID; every log line of the request carries it",
                "required": true,
                "schema": { "type": "string", "minLength": 1, "maxLength": crate::startup::MAX_REQUEST_ID_CHARS }
            } },
            "schemas": Value::Object(schemas)
        }
    })
}

/// The document as committed: pretty JSON with a final newline.
pub fn document_text() -> String {
    serde_json::to_string_pretty(&document()).unwrap_or_default() + "\n"
}
