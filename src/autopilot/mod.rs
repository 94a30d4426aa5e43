//! The built-in vehicle's MAVLink behaviour (SPEC 5), sans-IO: it owns a `sim::Vehicle`, is fed
//! time and uplink frames, and is polled for downlink frames.
