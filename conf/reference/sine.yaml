defaults: [base_reference]
kind: sine
amplitude: 1.0   # cm
period: 4.0      # s
