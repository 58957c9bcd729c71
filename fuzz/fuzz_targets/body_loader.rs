//! Fuzz target: arbitrary bytes through the body loader. It must never panic; a body that loads
//! must be usable (a character can be made and stepped).
#![no_main]

use dsnet::body::BodyModel;
use dsnet::character::Character;
use dsnet::model::{Model, ModelParams};
use libfuzzer_sys::fuzz_target;
use std::sync::Arc;

fuzz_target!(|data: &[u8]| {
    if let Ok(body) = BodyModel::from_bytes(data) {
        let j = body.num_joints();
        let model = Arc::new(
            Model::from_body(body, &ModelParams::default()).expect("a loaded body is valid"),
        );
        let mut ch = Character::new(model, &[]).expect("a character of a valid body");
        let pose = vec![0.1f32; 3 * j];
        ch.step(&pose, &[0.0, 0.0, 0.0]).expect("a valid pose");
        let _ = ch.normals();
    }
});
