//! The demo's process-wide cache: built on first use, shared by the models that use it, released
//! when the last of them is freed (so a plugin that is unloaded, or an engine that hot-reloads,
//! keeps nothing of the demo alive).

use std::sync::{Arc, Mutex, MutexGuard, PoisonError, Weak};

/// One cached value, held weakly: the [`Lease`]s of the models keep it alive.
pub(crate) struct Shared<T> {
    slot: Mutex<Weak<T>>,
}

impl<T> Shared<T> {
    /// An empty cache.
    pub(crate) const fn new() -> Shared<T> {
        Shared { slot: Mutex::new(Weak::new()) }
    }

    fn lock(&self) -> MutexGuard<'_, Weak<T>> {
        // The slot is a plain `Weak`: a panic elsewhere cannot leave it half written.
        self.slot.lock().unwrap_or_else(PoisonError::into_inner)
    }

    /// The cached value, built by `build` when no lease holds it (builders run one at a time).
    pub(crate) fn lease<E>(
        &'static self,
        build: impl FnOnce() -> Result<T, E>,
    ) -> Result<Lease<T>, E> {
        let mut slot = self.lock();
        let value = match slot.upgrade() {
            Some(v) => v,
            None => {
                let v = Arc::new(build()?);
                *slot = Arc::downgrade(&v);
                v
            }
        };
        Ok(Lease { value: Some(value), cache: self })
    }
}

/// A share of a cached value; the last one dropped releases the value and the cache's own
/// bookkeeping (its `Weak`), so nothing stays allocated.
pub(crate) struct Lease<T: 'static> {
    value: Option<Arc<T>>,
    cache: &'static Shared<T>,
}

impl<T> std::ops::Deref for Lease<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.value.as_deref().expect("a lease holds its value until dropped")
    }
}

impl<T> Drop for Lease<T> {
    fn drop(&mut self) {
        let mut slot = self.cache.lock();
        drop(self.value.take());
        if slot.strong_count() == 0 {
            // Frees the shared allocation, which the `Weak` alone would keep.
            *slot = Weak::new();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_last_lease_releases_the_value_and_a_new_lease_rebuilds_it() {
        static CACHE: Shared<Vec<u8>> = Shared::new();
        let builds = std::cell::Cell::new(0);
        let build = || {
            builds.set(builds.get() + 1);
            Ok::<_, ()>(vec![7u8; 1000])
        };
        let a = CACHE.lease(build).unwrap();
        let b = CACHE.lease(build).unwrap();
        assert_eq!((builds.get(), a.len(), b[0]), (1, 1000, 7));
        drop(a);
        assert_eq!(CACHE.lock().strong_count(), 1, "a lease still holds it");
        drop(b);
        assert_eq!(CACHE.lock().weak_count(), 0, "the Weak is gone, the allocation freed");
        let c = CACHE.lease(build).unwrap();
        assert_eq!((builds.get(), c.len()), (2, 1000));
        let e: Result<Lease<Vec<u8>>, &str> = {
            static EMPTY: Shared<Vec<u8>> = Shared::new();
            EMPTY.lease(|| Err("refused"))
        };
        assert_eq!(e.err(), Some("refused"));
    }
}
