use super::*;
use crate::StoreError as E;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_authenticate_until_revoked_and_are_stored_hashed() {
    each_engine(|db| async move {
        let s = &db.store;
        let alpha = s.create_team("alpha", T0).await.unwrap();
        let beta = s.create_team("beta", T0).await.unwrap().id;
        assert!(matches!(
            s.create_team("alpha", T0).await,
            Err(E::Conflict { .. })
        ));
        assert_eq!(s.get_team(alpha.id).await.unwrap(), alpha);
        assert_eq!(s.list_teams().await.unwrap().len(), 2);

        let admin = s
            .create_token(alpha.id, &spec(Role::Admin, "laptop"), T0)
            .await
            .unwrap();
        let worker = s
            .create_token(alpha.id, &spec(Role::Worker, ""), T0 + 1)
            .await
            .unwrap();
        assert_ne!(admin.secret, worker.secret);
        assert!(admin.secret.starts_with(SECRET_PREFIX));

        let info = s.authenticate(&admin.secret, T0).await.unwrap().unwrap();
        assert_eq!(
            info,
            TokenInfo {
                token_id: admin.id,
                team_id: alpha.id,
                role: Role::Admin,
                expires_at: None,
            }
        );
        assert_eq!(
            s.authenticate(&worker.secret, T0)
                .await
                .unwrap()
                .unwrap()
                .role,
            Role::Worker
        );
        assert_eq!(s.authenticate("apex_nope", T0).await.unwrap(), None);
        assert_eq!(s.authenticate("", T0).await.unwrap(), None);

        // Only the hash is in the database.
        let stored = db
            .raw_strings("SELECT secret_sha256 FROM tokens ORDER BY created_at")
            .await;
        assert_eq!(stored.len(), 2);
        assert_ne!(stored[0], admin.secret);
        assert!(!stored[0].contains(&admin.secret[SECRET_PREFIX.len()..]));
        assert_eq!(stored[0], sha256_hex(admin.secret.as_bytes()));

        // Revoking: another team cannot; the owner can; twice is fine.
        assert!(matches!(
            s.revoke_token(Some(beta), admin.id, T0).await,
            Err(E::NotFound { what: "token" })
        ));
        s.revoke_token(Some(alpha.id), admin.id, T0 + 5)
            .await
            .unwrap();
        s.revoke_token(Some(alpha.id), admin.id, T0 + 6)
            .await
            .unwrap();
        assert_eq!(s.authenticate(&admin.secret, T0).await.unwrap(), None);
        assert!(s.authenticate(&worker.secret, T0).await.unwrap().is_some());

        let listed = s.list_tokens(Some(alpha.id)).await.unwrap();
        assert_eq!(listed.len(), 2);
        assert_eq!(listed[0].id, admin.id);
        assert!(listed[0].revoked);
        assert_eq!(listed[0].revoked_at, Some(T0 + 5));
        assert_eq!(listed[0].label, "laptop");
        assert!(!listed[1].revoked);
        assert!(s.list_tokens(Some(beta)).await.unwrap().is_empty());

        assert!(matches!(
            s.create_token(TeamId::new_random(), &spec(Role::Viewer, ""), T0)
                .await,
            Err(E::NotFound { what: "team" })
        ));
    })
    .await;
}

/// Issue 13: tokens expire, record their last use to the minute, and can be
/// listed and revoked across teams by the operator.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tokens_expire_record_their_last_use_and_are_listed_for_every_team() {
    each_engine(|db| async move {
        let s = &db.store;
        let alpha = s.create_team("alpha", T0).await.unwrap().id;
        let beta = s.create_team("beta", T0).await.unwrap().id;
        let day = 24 * 3600 * 1000;
        let expiring = TokenSpec {
            role: Role::Submitter,
            label: "ci".into(),
            expires_at: Some(T0 + day),
        };
        let short = s.create_token(alpha, &expiring, T0).await.unwrap();
        let forever = s
            .create_token(beta, &spec(Role::Viewer, ""), T0)
            .await
            .unwrap();
        let info = s.authenticate(&short.secret, T0 + day - 1).await.unwrap();
        assert_eq!(info.map(|i| i.expires_at), Some(Some(T0 + day)));
        assert_eq!(
            s.authenticate(&short.secret, T0 + day).await.unwrap(),
            None,
            "expired at its expiry"
        );
        assert!(s
            .authenticate(&forever.secret, T0 + 1000 * day)
            .await
            .unwrap()
            .is_some());
        // An expiry must lie in the future.
        let past = TokenSpec {
            expires_at: Some(T0),
            ..expiring.clone()
        };
        assert!(matches!(
            s.create_token(alpha, &past, T0).await,
            Err(E::InvalidInput(_))
        ));

        // Last use: recorded, then left alone for a minute.
        s.touch_token(short.id, T0 + 10).await.unwrap();
        s.touch_token(short.id, T0 + 20).await.unwrap();
        let used = |list: Vec<TokenRecord>, id| list.into_iter().find(|t| t.id == id).unwrap();
        let t = used(s.list_tokens(Some(alpha)).await.unwrap(), short.id);
        assert_eq!(
            (t.last_used_at, t.expires_at),
            (Some(T0 + 10), Some(T0 + day))
        );
        s.touch_token(short.id, T0 + 10 + TOKEN_USE_RESOLUTION_MS)
            .await
            .unwrap();
        let t = used(s.list_tokens(Some(alpha)).await.unwrap(), short.id);
        assert_eq!(t.last_used_at, Some(T0 + 10 + TOKEN_USE_RESOLUTION_MS));
        assert_eq!(
            used(s.list_tokens(None).await.unwrap(), forever.id).last_used_at,
            None
        );

        // Every team's tokens, and a revocation by the operator.
        assert_eq!(s.list_tokens(None).await.unwrap().len(), 2);
        let revoked = s.revoke_token(None, forever.id, T0 + 30).await.unwrap();
        assert!(revoked.revoked);
        assert_eq!(revoked.team_id, beta);
        assert_eq!(
            s.authenticate(&forever.secret, T0 + 31).await.unwrap(),
            None
        );
        assert!(matches!(
            s.revoke_token(None, TokenId::new_random(), T0).await,
            Err(E::NotFound { what: "token" })
        ));
    })
    .await;
}
