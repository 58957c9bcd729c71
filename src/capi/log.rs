//! The diagnostic callback (`dsnet_set_log_callback`): every failure's message (the text
//! `dsnet_last_error()` then returns) at `DSNET_LOG_ERROR`, load-time warnings (a kernel level
//! forced below the CPU's best, a dynamics file reading more betas than the body has) at
//! `DSNET_LOG_WARNING`, and one line per load at `DSNET_LOG_INFO`.
//!
//! Messages are produced only on failures and at load, never by a successful step, so the
//! callback costs the hot path nothing.

use std::ffi::{c_char, c_void, CString};
use std::sync::RwLock;

use crate::dynamics::InputSpec;
use crate::features::FeatureBlock;
use crate::kernels::{Isa, ISA_ENV};
use crate::model::{Model, ModelParams};

/// The severity of a diagnostic message.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum dsnet_log_level {
    /// A call failed; the message is the one `dsnet_last_error()` returns on that thread.
    Error = 0,
    /// Something works, but probably not as the caller meant (a forced kernel level, inputs a
    /// dynamics file reads that the body cannot give).
    Warning = 1,
    /// What a load made (counts, kernel level, dynamics).
    Info = 2,
}

/// A diagnostic callback: `level`, a NUL-terminated UTF-8 `message` valid during the call, and the
/// `user_data` given to `dsnet_set_log_callback()`. It is called on the thread whose call produced
/// the message, possibly on several threads at once; it may call dsnet functions.
pub type dsnet_log_fn = Option<
    unsafe extern "C" fn(level: dsnet_log_level, message: *const c_char, user_data: *mut c_void),
>;

/// The installed callback and its user data (as an address, so the pair is `Send`).
static CALLBACK: RwLock<
    Option<(unsafe extern "C" fn(dsnet_log_level, *const c_char, *mut c_void), usize)>,
> = RwLock::new(None);

/// Installs `callback` (NULL removes it) with `user_data`, passed back on every call; replaces an
/// earlier one. Thread-safe; a message being delivered on another thread may still reach the
/// previous callback. Allocates nothing.
#[no_mangle]
pub extern "C" fn dsnet_set_log_callback(callback: dsnet_log_fn, user_data: *mut c_void) {
    let entry = callback.map(|f| (f, user_data as usize));
    // A poisoned lock (a panic while holding it cannot happen: nothing panics under it) is used
    // as is.
    *CALLBACK.write().unwrap_or_else(|e| e.into_inner()) = entry;
}

/// Sends `message` to the callback, if one is installed (no lock is held during the call).
pub(crate) fn emit(level: dsnet_log_level, message: &str) {
    let Some((callback, user_data)) = *CALLBACK.read().unwrap_or_else(|e| e.into_inner()) else {
        return;
    };
    let text = CString::new(message.replace('\0', "\\0")).unwrap_or_default();
    // SAFETY: the callback was installed by the caller of dsnet_set_log_callback as a function of
    // this signature; `text` outlives the call.
    unsafe { callback(level, text.as_ptr(), user_data as *mut c_void) };
}

/// The diagnostics of a model load with `params`: a warning per suspicious setting, then the
/// summary line.
pub(crate) fn model_loaded(model: &Model, params: &ModelParams) {
    if CALLBACK.read().map(|c| c.is_none()).unwrap_or(false) {
        return;
    }
    for warning in load_warnings(model, params, std::env::var(ISA_ENV).ok().as_deref()) {
        emit(dsnet_log_level::Warning, &warning);
    }
    let dynamics = match model.dynamics() {
        Some(d) => format!("dynamics with latent width {}", d.latent_width()),
        None => "no dynamics".to_string(),
    };
    emit(
        dsnet_log_level::Info,
        &format!(
            "loaded a model: {} vertices, {} joints, {} betas, {dynamics}, kernel level `{}`",
            model.num_vertices(),
            model.num_joints(),
            model.num_betas(),
            model.kernels().isa()
        ),
    );
}

/// The load-time warnings of `model`, loaded with `params` while `DSNET_ISA` was `env_isa`.
fn load_warnings(model: &Model, params: &ModelParams, env_isa: Option<&str>) -> Vec<String> {
    let mut warnings = Vec::new();
    let used = model.kernels().isa();
    let best = Isa::best();
    if used != best {
        let why = match (params.isa, env_isa.map(str::trim).filter(|s| !s.is_empty())) {
            (Some(_), _) => "by dsnet_model_params.isa".to_string(),
            (None, Some(env)) => format!("by {ISA_ENV}={env}"),
            (None, None) => "by the build".to_string(),
        };
        warnings.push(format!(
            "kernel level `{used}` forced {why}: this CPU's best is `{best}`, steps run slower"
        ));
    }
    if params.parallel_step && !model.parallel_step() {
        warnings.push(format!(
            "parallel_step is set but the model has {} thread(s): a single character's frame runs \
             on its calling thread alone (set threads to 2 or more)",
            model.threads()
        ));
    }
    if let Some(InputSpec::Features(features)) = model.dynamics().map(|d| d.input()) {
        for block in features.blocks() {
            if let FeatureBlock::Betas { count } = block {
                if *count > model.num_betas() {
                    warnings.push(format!(
                        "the dynamics file reads {count} betas but the body has {}: features {}..{count} are always 0",
                        model.num_betas(),
                        model.num_betas()
                    ));
                }
            }
        }
    }
    warnings
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capi::status::{guard, Failure};
    use std::sync::Mutex;

    /// What the test callback received: (level, message) pairs.
    static RECEIVED: Mutex<Vec<(dsnet_log_level, String)>> = Mutex::new(Vec::new());

    unsafe extern "C" fn record(
        level: dsnet_log_level,
        message: *const c_char,
        user_data: *mut c_void,
    ) {
        assert_eq!(user_data as usize, 0x5eed);
        // SAFETY: the library passes a NUL-terminated message valid during the call.
        let text = unsafe { std::ffi::CStr::from_ptr(message) }.to_string_lossy().into_owned();
        RECEIVED.lock().unwrap().push((level, text));
    }

    #[test]
    fn a_failure_reaches_the_callback_with_the_last_error_text() {
        dsnet_set_log_callback(Some(record), 0x5eed as *mut c_void);
        let marker = "log test: argument `x` is invalid\0 (interior NUL)";
        guard(|| Err(Failure::invalid(marker)));
        // SAFETY: dsnet_last_error never returns NULL and is NUL-terminated.
        let last = unsafe { std::ffi::CStr::from_ptr(crate::capi::dsnet_last_error()) };
        let last = last.to_str().unwrap().to_owned();
        dsnet_set_log_callback(None, std::ptr::null_mut());
        guard(|| Err(Failure::invalid("log test: after removal")));
        let received = RECEIVED.lock().unwrap();
        // Other tests may fail calls concurrently while the callback is installed: look for ours.
        let ours: Vec<_> = received.iter().filter(|(_, m)| m.starts_with("log test:")).collect();
        assert_eq!(ours.len(), 1, "{ours:?}");
        assert_eq!(ours[0].0, dsnet_log_level::Error);
        assert_eq!(ours[0].1, last);
        assert!(last.contains("\\0"), "the interior NUL is escaped as in dsnet_last_error: {last}");
    }

    #[cfg(feature = "demo")]
    #[test]
    fn forced_level_and_a_lone_parallel_step_are_warnings_naming_their_source() {
        let scalar = ModelParams { isa: Some(Isa::Scalar), ..Default::default() };
        let model = Model::load_body(None, &scalar).unwrap();
        let warnings = load_warnings(&model, &scalar, None);
        if Isa::best() == Isa::Scalar {
            assert!(warnings.is_empty());
        } else {
            assert_eq!(warnings.len(), 1, "{warnings:?}");
            assert!(
                warnings[0].contains("`scalar` forced by dsnet_model_params.isa"),
                "{warnings:?}"
            );
        }
        let alone = ModelParams { parallel_step: true, threads: 1, ..Default::default() };
        let model = Model::load_body(None, &alone).unwrap();
        let warnings = load_warnings(&model, &alone, None);
        assert!(warnings.iter().any(|w| w.contains("parallel_step is set")), "{warnings:?}");
        let two = ModelParams { parallel_step: true, threads: 2, ..Default::default() };
        let model = Model::load_body(None, &two).unwrap();
        assert!(!load_warnings(&model, &two, None).iter().any(|w| w.contains("parallel_step")));
        if std::env::var_os(ISA_ENV).is_none() {
            let auto = ModelParams::default();
            let model = Model::load_body(None, &auto).unwrap();
            assert!(
                load_warnings(&model, &auto, None).is_empty(),
                "the best level warns of nothing"
            );
        }
    }
}
