import harness as H
from exp4 import scaled_keep_c
H.run('B_steer x3 keep C', builder=scaled_keep_c(3.0))
