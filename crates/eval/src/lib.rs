//! dcomplete-eval
