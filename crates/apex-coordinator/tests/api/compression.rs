//! Responses are compressed where the client accepts it, except the event
//! stream and small bodies.

use std::io::Read;

use reqwest::header::{ACCEPT_ENCODING, CONTENT_ENCODING};
use reqwest::StatusCode;
use serde_json::json;

use crate::helpers::*;

#[tokio::test]
async fn big_answers_are_compressed_when_asked_and_the_event_stream_never() {
    let db = TestDb::fresh(Engine::Sqlite).await.expect("sqlite");
    let app = spawn_app(test_config(&db)).await;
    for i in 0..6 {
        let body = json!({"name": format!("job-{i}"), "problem": {"name": "zdt1"},
                          "algorithm": {"population": 8, "generations": 1, "seed": i}});
        let r = app
            .client
            .post(app.url("/jobs"))
            .bearer_auth(ADMIN_TOKEN)
            .json(&body)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), StatusCode::CREATED);
    }
    let plain = app.get(ADMIN_TOKEN, "/jobs").await;
    assert!(plain.headers().get(CONTENT_ENCODING).is_none());
    let plain = plain.bytes().await.unwrap();
    assert!(plain.len() > 1024, "{} bytes", plain.len());
    let r = app
        .client
        .get(app.url("/jobs"))
        .bearer_auth(ADMIN_TOKEN)
        .header(ACCEPT_ENCODING, "gzip")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert_eq!(r.headers().get(CONTENT_ENCODING).unwrap(), "gzip");
    let zipped = r.bytes().await.unwrap();
    let mut unzipped = Vec::new();
    flate2::read::GzDecoder::new(&zipped[..])
        .read_to_end(&mut unzipped)
        .unwrap();
    assert_eq!(unzipped, plain, "the same answer");
    assert!(
        zipped.len() * 3 < plain.len(),
        "{} of {} bytes",
        zipped.len(),
        plain.len()
    );
    let r = app
        .client
        .get(app.url("/jobs"))
        .bearer_auth(ADMIN_TOKEN)
        .header(ACCEPT_ENCODING, "br")
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers().get(CONTENT_ENCODING).unwrap(), "br");
    // The event stream is sent as it is, whatever the client accepts.
    let jobs: Vec<apex_proto::JobView> = app.get_json(ADMIN_TOKEN, "/jobs").await;
    let r = app
        .client
        .get(app.url(&format!("/jobs/{}/events", jobs[0].id)))
        .bearer_auth(ADMIN_TOKEN)
        .header(ACCEPT_ENCODING, "gzip, br")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), StatusCode::OK);
    assert!(r.headers().get(CONTENT_ENCODING).is_none());
    drop(r);
    app.stop().await;
}
