//! inclino's shared-memory contract (iceoryx2, `ipc` service type): the payload types
//! other processes subscribe to, the service names of a site, and the ports that publish
//! and receive batches with every drop counted.
//!
//! ## Public API
//!
//! Everything public at the crate's root (the `api_lists` test holds this list to the code):
//!
//! - `access`: owner-only shared memory of a site.
//! - `payload`: the `#[repr(C)]` payloads of the services.
//! - `services`: a site's three services and their ports.
//! - `site_lock`: one publisher of a kind a site.
//! - `iceoryx2`: iceoryx2 itself, re-exported, so a user builds against the same version.
//! - `ALARM_LEVEL_NONE`, `BatchHeader`, `EventSample`, `OrientationSample`, `RawSample`:
//!   re-exported from `payload`.
//! - `BatchPublisher`, `BatchSubscriber`, `Delivery`, `DropCounter`, `EventTopic`, `Limits`,
//!   `OpenError`, `OrientationTopic`, `PUBLISHER_LINGER`, `PublishError`, `RawTopic`,
//!   `ReceiveError`, `SiteServices`, `Topic`, `Wakeups`, `cleanup_dead_nodes`, `dead_node_names`,
//!   `linger`, `node`: re-exported from `services`.
//! - `Publishes`, `SiteLock`, `SiteLockError`, `lock_site`, `not_running_warning`, `running_sites`:
//!   re-exported from `site_lock`.

#![deny(unsafe_code)]

pub mod access;
// iceoryx2's `ZeroCopySend` derive and `type_name` are `unsafe`: the only unsafe code of
// inclino, each use with its reason.
#[allow(unsafe_code)]
pub mod payload;
pub mod services;
pub mod site_lock;

pub use iceoryx2;
pub use payload::{ALARM_LEVEL_NONE, BatchHeader, EventSample, OrientationSample, RawSample};
pub use services::{
    BatchPublisher, BatchSubscriber, Delivery, DropCounter, EventTopic, Limits, OpenError,
    OrientationTopic, PUBLISHER_LINGER, PublishError, RawTopic, ReceiveError, SiteServices, Topic,
    Wakeups, cleanup_dead_nodes, dead_node_names, linger, node,
};
pub use site_lock::{
    Publishes, SiteLock, SiteLockError, lock_site, not_running_warning, running_sites,
};
