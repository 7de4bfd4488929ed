//! zenohd's REST plugin as the shared library zenohd loads (`libzenoh_plugin_rest.so`).
//!
//! The plugin crate declares its loader symbols only with its `dynamic_plugin` feature, which
//! also pulls its default features in; this library declares them itself over the same plugin.

zenoh_plugin_trait::declare_plugin!(zenoh_plugin_rest::RestPlugin);
