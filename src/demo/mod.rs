//! The embedded demo, behind the default-on cargo feature `demo`: a procedurally generated
//! SMPL-like body ([`body`]), an untrained DSNet for it with the research architecture at full
//! size ([`dynamics`]), and the mesh-hierarchy builder both rest on ([`hierarchy`]). Examples,
//! tests and benchmarks run on them without the licensed SMPL files; an engine that ships only
//! its own model files builds without them (`--no-default-features`).
//!
//! The demo is built in memory the first time a model asks for it and kept while a model uses it:
//! the cache holds it weakly, so freeing the last demo model releases it (about 20 MB) — what an
//! engine that hot-reloads plugins needs.

pub mod body;
mod cache;
pub mod dynamics;
pub mod hierarchy;
mod rng;

/// The copies a demo model owns: the body and, when asked for, the dynamics model with its file
/// bytes (for the model identity).
pub(crate) type DemoParts =
    (crate::body::BodyModel, Option<(crate::dynamics::DynamicsModel, Vec<u8>)>);

/// What a model built on the demo keeps alive (the cached body, dynamics model and file bytes);
/// dropping the last one releases them.
pub(crate) struct DemoLease {
    _body: cache::Lease<crate::body::BodyModel>,
    _dynamics: Option<(cache::Lease<crate::dynamics::DynamicsModel>, cache::Lease<Vec<u8>>)>,
}

impl DemoLease {
    /// The demo body (and, with `latent`, the demo dynamics) for a model: the lease and copies
    /// of what the model owns (the body, the dynamics model, the file bytes for its identity).
    pub(crate) fn take(
        latent: Option<dynamics::DemoLatent>,
    ) -> crate::Result<(DemoLease, DemoParts)> {
        let body = body::demo_body_lease();
        let body_copy = crate::body::BodyModel::clone(&body);
        let (lease, copy) = match latent {
            None => (None, None),
            Some(latent) => {
                let model = dynamics::demo_dynamics_lease(latent)?;
                let bytes = dynamics::demo_dynamics_bytes_lease(latent);
                let copy = (crate::dynamics::DynamicsModel::clone(&model), bytes.to_vec());
                (Some((model, bytes)), Some(copy))
            }
        };
        Ok((DemoLease { _body: body, _dynamics: lease }, (body_copy, copy)))
    }
}

impl std::fmt::Debug for DemoLease {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("DemoLease")
    }
}
