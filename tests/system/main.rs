//! System tests: real processes over real iceoryx2 and zenoh.

mod bus;
mod camera;
mod fly;
mod launch;
mod link;
mod obstacle;
mod planning;
mod records;
mod sim;
mod split;
mod vo;
