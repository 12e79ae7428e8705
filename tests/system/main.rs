//! System tests: real processes over real iceoryx2 and zenoh.

mod bus;
mod launch;
mod link;
mod records;
