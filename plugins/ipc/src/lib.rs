//! inclino's shared-memory contract (iceoryx2, `ipc` service type): the payload types
//! other processes subscribe to, the service names of a site, and the ports that publish
//! and receive batches with every drop counted.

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
