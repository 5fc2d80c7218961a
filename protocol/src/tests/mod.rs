//! Tests against real iceoryx2 services.
