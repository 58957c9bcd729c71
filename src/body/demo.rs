//! The embedded demo body (being written).
use super::BodyModel;
/// The embedded demo body.
pub fn demo_body() -> BodyModel {
    unimplemented!()
}
