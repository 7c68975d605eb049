//! dcomplete-net
