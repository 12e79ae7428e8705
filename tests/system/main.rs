//! System tests: real processes over real iceoryx2 and zenoh.

mod bus;
mod camera;
mod examples;
mod faults;
mod fly;
mod ground;
mod launch;
mod link;
mod obstacle;
mod planning;
mod records;
mod security;
mod sim;
mod split;
mod vo;
