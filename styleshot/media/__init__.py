"""What a person looks at: matplotlib figures (`plots`) and rollout GIFs and frame strips (`frames`). Nothing
here changes what a stage trains, so neither module is in a content key's code fingerprint."""
