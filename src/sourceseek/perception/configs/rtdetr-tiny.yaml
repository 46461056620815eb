# sourceseek RT-DETR-tiny: a scaled-down RT-DETR for one small object on a 120x200 camera image.
# YOLOv8n-like backbone (Conv/C2f, P3/8..P5/32), AIFI on P5, RepC3 neck at 128 channels,
# RTDETRDecoder with hidden dim 128, 100 queries, 4 sampling points, 4 heads, 3 decoder layers, FFN 512.
# Trained from scratch (pretrained=False). About 3.3 M parameters with nc=1 (see models/rtdetr.md).
nc: 1

backbone:
  # [from, repeats, module, args]
  - [-1, 1, Conv, [16, 3, 2]] # 0-P1/2
  - [-1, 1, Conv, [32, 3, 2]] # 1-P2/4
  - [-1, 1, C2f, [32, True]] # 2
  - [-1, 1, Conv, [64, 3, 2]] # 3-P3/8
  - [-1, 2, C2f, [64, True]] # 4
  - [-1, 1, Conv, [128, 3, 2]] # 5-P4/16
  - [-1, 2, C2f, [128, True]] # 6
  - [-1, 1, Conv, [256, 3, 2]] # 7-P5/32
  - [-1, 1, C2f, [256, True]] # 8

head:
  - [-1, 1, Conv, [128, 1, 1, None, 1, 1, False]] # 9 input_proj.2
  - [-1, 1, AIFI, [512, 4]] # 10
  - [-1, 1, Conv, [128, 1, 1]] # 11, Y5, lateral_convs.0

  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 12
  - [6, 1, Conv, [128, 1, 1, None, 1, 1, False]] # 13 input_proj.1
  - [[-2, -1], 1, Concat, [1]] # 14
  - [-1, 1, RepC3, [128]] # 15, fpn_blocks.0
  - [-1, 1, Conv, [128, 1, 1]] # 16, Y4, lateral_convs.1

  - [-1, 1, nn.Upsample, [None, 2, "nearest"]] # 17
  - [4, 1, Conv, [128, 1, 1, None, 1, 1, False]] # 18 input_proj.0
  - [[-2, -1], 1, Concat, [1]] # 19
  - [-1, 1, RepC3, [128]] # 20, X3, fpn_blocks.1

  - [-1, 1, Conv, [128, 3, 2]] # 21, downsample_convs.0
  - [[-1, 16], 1, Concat, [1]] # 22 cat Y4
  - [-1, 1, RepC3, [128]] # 23, F4, pan_blocks.0

  - [-1, 1, Conv, [128, 3, 2]] # 24, downsample_convs.1
  - [[-1, 11], 1, Concat, [1]] # 25 cat Y5
  - [-1, 1, RepC3, [128]] # 26, F5, pan_blocks.1

  # RTDETRDecoder(nc, ch, hd=128, nq=100, ndp=4, nh=4, ndl=3, d_ffn=512)
  - [[20, 23, 26], 1, RTDETRDecoder, [nc, 128, 100, 4, 4, 3, 512]] # 27
