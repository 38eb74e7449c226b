//! Turning wgpu's error model into `yamata_compute::Error`.
//!
//! wgpu does not return most errors: it sends them to the device's error
//! sink, where the innermost matching *error scope* of the calling thread
//! catches them, and anything uncaught goes to the uncaptured-error handler,
//! whose default is to panic. So every call that can fail is wrapped in an
//! [`ErrorScope`], the device gets a handler that only logs, and device loss
//! is remembered in [`LostState`] so later calls fail cleanly instead of
//! tripping over a dead device.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::{Arc, Mutex, PoisonError};

use yamata_compute::{BackendKind, Error, Result};

pub(crate) fn driver(message: impl Into<String>) -> Error {
    Error::Driver {
        backend: BackendKind::Wgpu,
        message: message.into(),
    }
}

/// The three error scopes (validation, internal, out of memory) pushed
/// together, so one `pop` answers "did anything in between fail?".
///
/// Scopes are thread-local (wgpu's `std` feature), so push and pop happen in
/// the same call on the same thread. Field order is the reverse of the push
/// order: if the scope is dropped unpopped (an early `?`), the fields drop in
/// declaration order, which is the order wgpu requires.
pub(crate) struct ErrorScope {
    validation: wgpu::ErrorScopeGuard,
    internal: wgpu::ErrorScopeGuard,
    out_of_memory: wgpu::ErrorScopeGuard,
}

impl ErrorScope {
    pub(crate) fn push(device: &wgpu::Device) -> Self {
        let out_of_memory = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let internal = device.push_error_scope(wgpu::ErrorFilter::Internal);
        let validation = device.push_error_scope(wgpu::ErrorFilter::Validation);
        Self {
            validation,
            internal,
            out_of_memory,
        }
    }

    /// The error caught, if any. Out of memory wins over the others because
    /// a failed allocation makes every later use of the object a validation
    /// error, and the first cause is the useful one.
    pub(crate) fn pop(self) -> Option<wgpu::Error> {
        let validation = pollster::block_on(self.validation.pop());
        let internal = pollster::block_on(self.internal.pop());
        let out_of_memory = pollster::block_on(self.out_of_memory.pop());
        out_of_memory.or(internal).or(validation)
    }

    /// Pop, mapping any error to `Error::Driver` prefixed with `what`.
    pub(crate) fn check(self, what: &str) -> Result<()> {
        match self.pop() {
            None => Ok(()),
            Some(e) => Err(driver(format!("{what}: {}", describe(&e)))),
        }
    }
}

/// The error's message with its chain of causes.
pub(crate) fn describe(error: &wgpu::Error) -> String {
    let mut text = error.to_string();
    let mut source = std::error::Error::source(error);
    while let Some(cause) = source {
        let cause_text = cause.to_string();
        // wgpu-core's description already contains the chain: don't repeat it.
        if !text.contains(&cause_text) {
            text.push_str("\n  caused by: ");
            text.push_str(&cause_text);
        }
        source = cause.source();
    }
    text
}

/// Remembers that (and why) the device was lost.
#[derive(Clone, Default)]
pub(crate) struct LostState(Arc<Mutex<Option<String>>>);

impl LostState {
    /// Register with the device so a loss is recorded, and install the
    /// uncaptured-error handler that logs instead of panicking.
    pub(crate) fn watch(device: &wgpu::Device, name: &str) -> Self {
        let state = Self::default();
        let lost = state.clone();
        let who = name.to_string();
        device.set_device_lost_callback(move |reason, message| {
            tracing::error!(device = %who, ?reason, "wgpu device lost: {message}");
            *lost.0.lock().unwrap_or_else(PoisonError::into_inner) =
                Some(format!("{reason:?}: {message}"));
        });
        let who = name.to_string();
        device.on_uncaptured_error(Arc::new(move |error: wgpu::Error| {
            // Every yamata call runs inside an ErrorScope, so this only sees
            // errors raised outside any call (e.g. asynchronously by wgpu).
            tracing::error!(device = %who, "uncaptured wgpu error: {}", describe(&error));
        }));
        state
    }

    pub(crate) fn check(&self) -> Result<()> {
        match &*self.0.lock().unwrap_or_else(PoisonError::into_inner) {
            None => Ok(()),
            Some(why) => Err(driver(format!("the device was lost ({why})"))),
        }
    }
}

/// Block until `index` has finished on the device and its callbacks (buffer
/// mappings) have run.
///
/// wgpu 30 returns timeouts as errors but turns any other device error
/// during a poll (device loss) into a panic (`handle_error_fatal`); that
/// panic is caught here and becomes `Error::Driver`, as the API promises.
pub(crate) fn wait(
    device: &wgpu::Device,
    lost: &LostState,
    index: wgpu::SubmissionIndex,
) -> Result<()> {
    let poll = catch_unwind(AssertUnwindSafe(|| {
        device.poll(wgpu::PollType::Wait {
            submission_index: Some(index),
            timeout: None,
        })
    }));
    match poll {
        Ok(Ok(_status)) => lost.check(),
        Ok(Err(e)) => {
            // A destroyed device refuses the wait before wgpu notices it is
            // lost; one plain poll runs the device-lost callback, so this
            // and every later call report the loss.
            poll_once(device);
            lost.check()?;
            Err(driver(format!("waiting for the device: {e}")))
        }
        Err(panic) => {
            let message = panic
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| panic.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "wgpu panicked while polling".into());
            lost.check()?;
            Err(driver(format!("waiting for the device: {message}")))
        }
    }
}

/// One non-blocking poll (runs ready callbacks). Panics inside wgpu's poll
/// are caught as in [`wait`]; the next check of `lost` reports a dead device.
pub(crate) fn poll_once(device: &wgpu::Device) {
    let _ = catch_unwind(AssertUnwindSafe(|| device.poll(wgpu::PollType::Poll)));
}
